"""One full cell cycle: sole -> belt + scan -> knots -> plan -> IK + execution with glue -> bead.

:func:`run_cell` runs every stage of the cell in one PyBullet world and writes one run folder;
:class:`RunSettings` holds everything that decides the result (a run is reproduced exactly from
its ``settings.json``). Frames: the scan is stitched in the belt frame (what a real cell has);
knots are found in it, carried to the world frame at the robot station by the encoder, planned
and executed there; the bead is measured in the sole frame against the true glue path.

:mod:`cell.datasample` holds the dataset's sample (``dataset_sample`` here is its old name).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import time
import warnings as _warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .checks import check_bool, check_choice, check_int, check_number
from .collisions import CollisionCheck, surface_points
from .conveyor import ConveyorConfig, SolePose
from .dispenser import GlueConfig
from .errors import CellError, CellWarning, InputError
from .io import atomic_path, write_json
from .jointlimits import JointMotion
from .profile import RobotProfile
from .quality import BeadModel
from .scanner import ScannerConfig
from .sole import SoleSpec
from .station import CellLayout
from .tracking import MODES, TrackingSettings, tilt_warning

__all__ = ["RunSettings", "CellResult", "STAGES", "stage_sole", "stage_scan", "stage_knots",
           "stage_plan", "stage_ik", "stage_execute", "stage_bead", "simulate", "write_run",
           "run_cell", "FILE_FRAMES"]

logger = logging.getLogger(__name__)

STAGES = ("sole", "scan", "knots", "plan", "ik", "execute", "bead")
REFERENCES = {"generated": "true glue path",
              "given": "glue path from the given rim",
              "mesh": "glue path from the mesh's top rim (no ground truth given)"}
"""The bead's reference, by the sole's ``rim_source`` (the headline's ``bead_reference``)."""
MAX_KNOTS = 10_000
"""The most knots a cycle takes from one scanned rim."""
MIN_SPEED_MM_S = 5.0
"""The slowest gluing speed a cycle accepts (slower runs would simulate for minutes)."""
CLOSED_LOOPS = ("periodic", "paper")
"""How a cycle closes its loop: ``periodic`` (C1 at the seam) or ``paper`` (first knot repeated)."""
"""The stages of a cycle, in order."""


@dataclass(frozen=True)
class RunSettings:
    """Everything that decides a cell cycle (units in the names; angles in degrees).

    Attributes:
        seed: the one seed of the run (sole shape if ``random_sole``, pose if ``random_pose``,
            scanner noise, glue scatter).
        sole: the parametric sole (ignored with ``mesh``).
        random_sole: draw the sole's size, side and shape from the seed instead.
        mesh: a user mesh (STL, OBJ, PLY in mm) instead of a parametric sole.
        pose: the sole's pose on the belt (belt frame).
        random_pose: draw the pose from the seed instead (within +-20 mm, +-30 mm, +-30 deg).
        margin_mm: the glue path runs this far inside the rim, along the top surface.
        scanner, conveyor: the profiler and the belt.
        n_knots: knots taken from the scanned rim (the paper: 169, 85, 43).
        knot_spacing: ``arc`` (equal arc length, this project's default), ``scan-lines``
            (equal belt travel on the smoothed glue path: one per scan line on each side, sparse
            where the rim runs across the belt at heel and toe) or ``subsample`` (the paper's:
            every k-th of the scanner's own rim points, raw, moved onto the glue path; only
            uneven knots make beta matter). See :mod:`cell.knots`.
        beta: knot-time exponent (0 uniform, 0.5 centripetal, 1 chordal).
        timing: ``uniform-scale`` (the paper), ``time-optimal`` or ``constant-speed``.
        closed: ``periodic`` (C1 loop, at rest at the seam) or ``paper`` (first knot repeated).
        v_max_mm_s, a_max_mm_s2: TCP limits.
        speed_mm_s: cruise speed of ``constant-speed`` (the glue's nominal speed too).
        rate_hz: controller rate of the task-space and joint trajectories.
        tilt_deg, lead_deg: nozzle tilt toward the inside, lead (+) / lag (-) along the travel.
        standoff_mm: nozzle tip height above the glue path along the nozzle axis.
        glue: dispenser settings (its ``nominal_speed_mm_s`` is set to ``speed_mm_s``); the
            cell's default synchronises the flow with the TCP speed and casts the droplets' rays
            every second physics step.
        bead: bead cross-section model.
        layout: the robot station (where the arm's base stands).
        robot: the arm: URDF, tool link and TCP offset, home, servo gains, joint limits.
        mode: ``stop-and-go`` (the belt stops the sole at the station) or ``tracking`` (the arm
            glues the sole on the running belt, :mod:`cell.tracking`).
        tracking: the encoder, its latency and the tracking window (``tracking`` mode).
        joints: how the TCP path becomes joint motion: nozzle-frame smoothing, and what a plan
            that breaks a joint limit gets (re-timed, or the run stops).
        collisions: the collision check of the arm's path before execution.
    """

    seed: int = 0
    sole: SoleSpec = field(default_factory=lambda: SoleSpec(side="left"))
    random_sole: bool = False
    mesh: str | None = None
    pose: SolePose = field(default_factory=SolePose)
    random_pose: bool = False
    margin_mm: float = 3.0
    scanner: ScannerConfig = field(default_factory=ScannerConfig)
    conveyor: ConveyorConfig = field(default_factory=ConveyorConfig)
    n_knots: int = 85
    knot_spacing: str = "arc"
    beta: float = 1.0
    timing: str = "constant-speed"
    closed: str = "periodic"
    v_max_mm_s: float = 500.0
    a_max_mm_s2: float = 2000.0
    speed_mm_s: float = 100.0
    rate_hz: float = 1000.0
    tilt_deg: float = 0.0
    lead_deg: float = 0.0
    standoff_mm: float = 5.0
    # rays every 2nd 1 ms step: chord error 5 um instead of 1 um, and 1.8x the real-time factor
    # of the glued cell (benchmarks/bench_dispenser.py, part 4)
    glue: GlueConfig = field(default_factory=lambda: GlueConfig(flow_mode="speed-synchronised",
                                                                ray_interval_steps=2))
    bead: BeadModel = field(default_factory=BeadModel)
    layout: CellLayout = field(default_factory=CellLayout)
    robot: RobotProfile = field(default_factory=RobotProfile)
    mode: str = "stop-and-go"
    tracking: TrackingSettings = field(default_factory=TrackingSettings)
    joints: JointMotion = field(default_factory=JointMotion)
    collisions: CollisionCheck = field(default_factory=CollisionCheck)

    def __post_init__(self):
        """Every setting is checked here, before any stage runs (a bad config costs nothing)."""
        from .knots import KNOT_SPACINGS
        from .planner import TIMING_LAWS

        check_int(self.seed, "seed", low=0)
        check_bool(self.random_sole, "random_sole")
        check_bool(self.random_pose, "random_pose")
        check_int(self.n_knots, "n_knots", low=4, high=MAX_KNOTS)
        check_choice(self.knot_spacing, "knot_spacing", KNOT_SPACINGS)
        check_choice(self.timing, "timing", TIMING_LAWS)
        check_choice(self.closed, "closed", CLOSED_LOOPS)
        check_choice(self.mode, "mode", MODES)
        check_number(self.beta, "beta", low=0.0, high=1.0)
        for name in ("margin_mm", "standoff_mm"):
            check_number(getattr(self, name), name, low=0.0, high=100.0)
        v_max = check_number(self.v_max_mm_s, "v_max_mm_s", positive=True, high=1e4)
        check_number(self.a_max_mm_s2, "a_max_mm_s2", positive=True, high=1e6)
        check_number(self.speed_mm_s, "speed_mm_s", low=MIN_SPEED_MM_S, high=v_max)
        check_number(self.rate_hz, "rate_hz", low=10.0, high=10_000.0)
        for name in ("tilt_deg", "lead_deg"):
            check_number(getattr(self, name), name, low=-60.0, high=60.0)
        for name, cls in (("sole", SoleSpec), ("pose", SolePose), ("scanner", ScannerConfig),
                          ("conveyor", ConveyorConfig), ("glue", GlueConfig), ("bead", BeadModel),
                          ("layout", CellLayout), ("robot", RobotProfile),
                          ("tracking", TrackingSettings), ("joints", JointMotion),
                          ("collisions", CollisionCheck)):
            if not isinstance(getattr(self, name), cls):
                raise InputError(f"{name} must be a {cls.__name__}, got "
                                 f"{type(getattr(self, name)).__name__}")
        if self.mesh is not None and not (isinstance(self.mesh, str) and self.mesh):
            raise InputError(f"mesh must be a file path or none, got {self.mesh!r}")
        if self.mesh is not None:  # missing, a folder, not a mesh, truncated: before any stage
            from .sole import check_mesh_file

            check_mesh_file(self.mesh)

    def to_dict(self) -> dict:
        """Plain JSON-ready values (nested settings as dicts)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> RunSettings:
        """Rebuild settings from :meth:`to_dict` output (unknown keys are an error)."""
        return _from_dict(cls, d, "settings")

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> RunSettings:
        """Read a run's ``settings.json``."""
        from .io import check_readable

        path = check_readable(path, "settings file")
        try:
            data = json.loads(path.read_text(encoding="utf-8-sig"))
        except ValueError as exc:  # UnicodeDecodeError too
            raise InputError(f"{path}: not JSON ({' '.join(str(exc).split())})") from None
        if not isinstance(data, dict):
            raise InputError(f"{path}: expected a JSON object of settings, got "
                             f"{type(data).__name__}")
        return cls.from_dict(data.get("settings", data))


def _from_dict(cls, d, where: str, proto=None):
    """A frozen dataclass from a dict: the given fields over ``proto`` (default: ``cls()``), so a
    nested settings object missing from ``d`` keeps the enclosing default's values (the run's
    glue, say, not GlueConfig's own defaults). Every error is an InputError naming the path."""
    if not isinstance(d, dict):
        raise InputError(f"{where}: expected an object, got {type(d).__name__}")
    proto = cls() if proto is None else proto
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise InputError(f"{where}: unknown setting(s) {', '.join(map(str, unknown))}")
    kwargs = {}
    for name, value in d.items():
        default = getattr(proto, name)
        if dataclasses.is_dataclass(default):
            value = _from_dict(type(default), value, f"{where}.{name}", default)
        elif isinstance(default, tuple) and isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        kwargs[name] = value
    try:
        return dataclasses.replace(proto, **kwargs)
    except InputError:
        raise
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: {' '.join(str(exc).split())}") from None


@dataclass(frozen=True, eq=False)
class CellResult:
    """Everything one cycle produced, stage by stage, in memory (and where it was written).

    Frames: ``scan`` and ``knots`` are in the belt frame, ``trajectory``, ``joints`` (its TCP
    targets), ``tracking`` and ``deposit`` in the world frame at the robot station, ``bead`` along
    ``bead_path_mm`` in the sole frame.

    Attributes:
        settings: the settings used.
        sole: the part (sole frame), with its ground truth when it has one.
        pose: the sole's pose on the belt.
        scan: the stitched point cloud (belt frame).
        knots: the run's ``n_knots`` knots with frames (belt frame).
        knot_sets: {n: Knots} for every count extracted (the run's and ``also_knots``).
        trajectory: the TCP trajectory through the knots (world frame): the plan, re-timed
            within the joint limits if it broke one (``stages["plan"]`` has the plan's figures).
        joints: the joint trajectory that was executed (its ``t_s`` is the executed timing),
            with its exact joint velocities and accelerations.
        tracking: what the arm did at every physics step.
        deposit: where the glue went.
        bead: the bead measured against ``bead_path_mm``.
        bead_reference: what ``bead_path_mm`` is (``"true glue path"`` or why another).
        bead_path_mm: (M, 3) the reference glue path the bead is judged against, sole frame.
        arm: the arm (its ``world`` is closed once the run is over: use its data fields only).
        sole_body: the sole's PyBullet body id in the run's world.
        belt_box_mm: (2, 3) the belt's box corners (low, high), world frame, mm.
        stages: per-stage figures (what ``summary.json`` holds under ``stages``).
        summary: the headline figures (executed, not planned, where they differ).
        warnings: one line per thing a user must know (re-timing, saturation, ...).
        timings_s: wall time per stage in [s].
        out_dir: the run folder, None until written.
        files: {name: path} of what was written.
        belt_motion: the belt while a ``tracking`` cycle ran (:class:`cell.tracking.BeltMotion`;
            None in ``stop-and-go``).
    """

    settings: RunSettings
    sole: Any
    pose: SolePose
    scan: Any
    knots: Any
    knot_sets: dict
    trajectory: Any
    joints: Any
    tracking: Any
    deposit: Any
    bead: Any
    bead_reference: str
    bead_path_mm: np.ndarray
    arm: Any
    sole_body: int
    belt_box_mm: np.ndarray
    stages: dict
    summary: dict
    warnings: tuple[str, ...]
    timings_s: dict
    out_dir: Path | None = None
    files: dict = field(default_factory=dict)
    belt_motion: Any = None


# -- the stages, in the order data flows ------------------------------------------------------
def stage_sole(settings: RunSettings, rng_sole: np.random.Generator,
               rng_pose: np.random.Generator):
    """The part and its pose on the belt: ``(Sole, SolePose)`` (sole frame, belt frame)."""
    from .sole import load_sole, make_sole

    if settings.mesh:  # its glue path: its own top rim, margin_mm inward
        sole = load_sole(settings.mesh, margin_mm=settings.margin_mm)
    else:
        spec = SoleSpec.random(rng_sole) if settings.random_sole else settings.sole
        sole = make_sole(spec, margin_mm=settings.margin_mm)
    pose = SolePose.random(rng_pose) if settings.random_pose else settings.pose
    return sole, pose


def stage_scan(world, settings: RunSettings, sole, pose: SolePose, rng: np.random.Generator):
    """Put the sole on the belt and scan it: ``(Conveyor, sole body id, Scan)`` (belt frame)."""
    from .conveyor import Conveyor
    from .scanner import scan_body

    belt = Conveyor(world, settings.conveyor)
    body = belt.place(sole, pose)
    return belt, body, scan_body(belt, body, scanner=settings.scanner, rng=rng)


def stage_knots(settings: RunSettings, points_belt: np.ndarray, counts: tuple[int, ...]) -> dict:
    """Cloud -> rim -> glue path -> knots with frames: ``{n: Knots}`` for every count (belt frame)."""
    from .knots import resample_knots, scan_rim_points
    from .plausible import check_whole_sole
    from .rim import RimSettings, extract_rim, inset_rim

    rim_s = RimSettings(noise_mm=min(settings.scanner.noise_mm, 2.0))
    rim = extract_rim(points_belt, rim_s)
    check_whole_sole(rim.points, points_belt, rim.belt_plane is not None)
    loop = inset_rim(rim, points_belt, settings.margin_mm, rim_s)  # the glue path
    raw = (scan_rim_points(rim, points_belt, loop=loop) if settings.knot_spacing == "subsample"
           else None)  # the scanner's own rim points, for the paper's knots
    return {n: resample_knots(loop, n, spacing=settings.knot_spacing, raw_points=raw)
            for n in dict.fromkeys(counts)}


def stage_plan(settings: RunSettings, knots_world: np.ndarray, joints=None):
    """The TCP trajectory through the knots (world frame): a :class:`~cell.planner.Trajectory`;
    with ``joints`` (a :class:`~cell.jointlimits.JointPath` on this path) within their limits."""
    from .limits import check_cycle
    from .planner import plan

    s = settings
    traj = plan(knots_world, beta=s.beta, v_max=s.v_max_mm_s, a_max=s.a_max_mm_s2, timing=s.timing,
                closed=True if s.closed == "periodic" else "paper",
                speed=s.speed_mm_s if s.timing == "constant-speed" else None, joints=joints)
    cruise = "speed_mm_s" if s.timing == "constant-speed" else "v_max_mm_s"
    name = cruise if traj.arc_length() / getattr(s, cruise) >= traj.duration / 2 else "a_max_mm_s2"
    check_cycle(traj.duration, name, getattr(s, name))
    return traj


def stage_ik(world, settings: RunSettings, traj, knots, obstacles, parts=None):
    """The arm on its station, its start configuration and the joint motion along the trajectory:
    ``(Arm, Trajectory, JointTrajectory, JointPeaks of the plan, StartPose or None,
    Clearance or None)``.

    The nozzle frames are splined along the path (C2 in arc length, from the knots' smoothed
    frames). The start is the profile's home, or searched along the path
    (:func:`cell.startpose.find_start`: joint-limit margin, manipulability, no collision). IK is
    solved on the plan's phase-plane grid and the joints become a C2 function of the path
    parameter (:func:`cell.jointlimits.solve_joint_path`). If the plan breaks a joint velocity or
    acceleration limit, it is re-timed within every limit (the returned trajectory;
    ``settings.joints.on_limit == "retime"``) or the run stops naming the joint and the sample
    (``JointLimitError``). The joint trajectory is then sampled at the controller rate with its
    exact velocities and accelerations, and checked for collisions (CollisionError).

    ``knots`` are the knots (frames) the trajectory passes, world frame. ``obstacles`` names
    the bodies around the arm, ``{"sole": id, "belt": id}`` (a sequence of ids is named
    ``body <id>``); the arm gets no contacts with them (it is position-controlled), so the
    collision check is what keeps it out of them. ``parts`` gives points on the surface of the
    parts the nozzle works on, ``{"sole": (M, 3) world mm}``: those are measured by their points
    (:mod:`cell.collisions`), not as bodies.
    """
    from .collisions import check_path
    from .errors import ReachError
    from .jointlimits import MAX_RETIME, check_joint_limits, joint_peaks, sample_joints, solve_joint_path
    from .planner import DEFAULT_GRID
    from .timing import grid_breaks
    from .toolframes import tcp_along

    s = settings
    path = traj.spline
    arm, frames, scene = _arm_and_frames(world, s, traj, knots, obstacles, parts)

    def tcp(u):
        return tcp_along(path, frames, u, s.standoff_mm)

    grid = grid_breaks(path, DEFAULT_GRID)
    tcp_grid, rot_grid = tcp(grid)
    start = _start(arm, s, tcp_grid, rot_grid, scene)
    joints = solve_joint_path(arm, grid, tcp, q0=None if start is None else start.q_rad,
                              acceleration_limit=s.robot.joint_acceleration_limit_rad_s2)
    peaks = joint_peaks(joints, traj.law)
    planned = traj
    if peaks.ratio > 1.0 + 1e-6:
        if s.joints.on_limit == "stop":
            check_joint_limits(joints, traj.law, s.rate_hz)  # raises, naming joint and sample
        traj = stage_plan(s, knots.positions, joints=joints)
        if traj.duration > MAX_RETIME * planned.duration:
            j, kind = peaks.worst
            raise ReachError(f"joint '{joints.joint_names[j]}' needs the plan "
                             f"{traj.duration / planned.duration:.0f}x slower to hold its {kind} "
                             "limit: the path passes a singularity or the IK changed branch",
                             reason=f"joint {kind}")
    jt = sample_joints(arm, joints, traj.law, traj.times(s.rate_hz), tcp,
                       slowdown=traj.duration / planned.duration)
    clearance = check_path(scene, jt.q_rad) if s.collisions.enabled else None
    return arm, traj, jt, peaks, start, clearance


def _arm_and_frames(world, s: RunSettings, traj, knots, obstacles, parts):
    """The arm of the robot profile on its station (no contacts with ``obstacles``: it is
    position-controlled), the nozzle frames along the plan's path (C2 in arc length from the
    knots' smoothed frames) and what its links must keep clear of (:class:`Clearances`)."""
    from .arm import check_reach
    from .collisions import Clearances
    from .station import load_profile
    from .toolframes import nozzle_frames, path_arc_length

    ends = path_arc_length(traj.spline, traj.spline.params)  # knot i at params[i]; the last closes
    frames = nozzle_frames(knots.normals, knots.tangents, ends[:len(knots.positions)],
                           loop_mm=float(ends[-1]), tilt_deg=s.tilt_deg, lead_deg=s.lead_deg,
                           smoothing_mm=s.joints.normal_smoothing_mm,
                           max_tilt_deg=s.joints.max_tilt_deg)
    arm = load_profile(world, s.robot, s.layout)
    bodies = dict(obstacles) if isinstance(obstacles, dict) else {f"body {b}": b for b in obstacles}
    for other in bodies.values():
        world.disable_collisions(arm.body, other)
    check_reach(arm, knots.positions, what="knot")
    parts = dict(parts or {})
    assert arm.mount is not None  # load_profile stands the arm on its stand
    scene = Clearances(arm, {"stand": arm.mount, **{n: b for n, b in bodies.items()
                                                    if n not in parts}},
                       s.collisions, parts=parts, mount="stand")
    return arm, frames, scene


def _scene_of(belt, body: int, sole, pose: SolePose) -> tuple[dict, dict]:
    """The bodies around the arm, ``{"sole", "belt"}``, and the sole as points on its surface
    (world frame, mm), where the belt is now: the ``obstacles`` and ``parts`` of :func:`stage_ik`."""
    sole_world = belt.belt_to_world(pose.to_belt(sole.vertices))
    return {"sole": body, "belt": belt.body}, {"sole": surface_points(sole_world, sole.faces)}


def _start(arm, s: RunSettings, tcp_mm, rot, scene):
    """The searched start configuration (:class:`~cell.startpose.StartPose`), or None when the
    profile gives a home."""
    from .startpose import find_start

    return None if s.robot.home_rad is not None else find_start(arm, tcp_mm, rot, clearances=scene)


def stage_ik_tracking(world, settings: RunSettings, traj, moving, knots, obstacles, parts=None):
    """The joint motion of a tracked cycle: ``(Arm, JointTrajectory, StartPose or None,
    Clearance or None)``; arguments as :func:`stage_ik`.

    The TCP targets depend on time, not only on the path (the belt moves them), so the joints
    cannot be a function of the path parameter: the nozzle frames are those of the plan's path
    (C2 in arc length), the positions are ``moving`` (:class:`cell.tracking.BeltTrajectory`) at the
    controller times, and the IK is solved sample by sample (:func:`cell.ik.solve_ik`, which says
    when the joints' velocity limits would need a slower cycle: a tracked cycle cannot wait).
    """
    from .collisions import check_path
    from .ik import solve_ik
    from .toolframes import offset_along_tool, path_arc_length

    s = settings
    arm, frames, scene = _arm_and_frames(world, s, traj, knots, obstacles, parts)
    t = moving.times(s.rate_hz)
    u, _, _ = traj.law.param(np.clip(t - moving.motion.sync_s, 0.0, traj.duration))
    rot = frames(path_arc_length(traj.spline, u))
    tcp = offset_along_tool(moving.sample(t)[0], rot, s.standoff_mm)
    start = _start(arm, s, tcp, rot, scene)
    jt = solve_ik(arm, tcp, rot, t_s=t, q0=None if start is None else start.q_rad)
    clearance = check_path(scene, jt.q_rad) if s.collisions.enabled else None
    return arm, jt, start, clearance


def stage_execute(world, settings: RunSettings, arm, joints, path_length_mm: float, targets,
                  rng: np.random.Generator, *, realtime: bool = False):
    """The arm runs the joint trajectory, with the profile's servo gains, while the dispenser
    lays glue: ``(TrackingLog, Deposit, TorqueDemand)`` (the last: the torques the trajectory
    asks of the motors, by inverse dynamics before it runs)."""
    from .dispenser import Dispenser
    from .execute import execute, torque_demand

    glue = dataclasses.replace(settings.glue, nominal_speed_mm_s=settings.speed_mm_s)
    t = joints.t_s - joints.t_s[0]  # the commanded TCP speed, for flow synchronised with it
    command = (t, np.linalg.norm(np.gradient(joints.tcp_mm, t, axis=0), axis=1)) if len(t) > 1 else None
    dispenser = Dispenser(world, glue, target_bodies=list(targets), rng=rng,
                          duration_s=joints.duration, path_length_mm=path_length_mm,
                          command_speed=command)
    demand = torque_demand(arm, joints)
    log = execute(world, arm, joints, on_step=dispenser.on_step, realtime=realtime,
                  position_gain_1_s=settings.robot.position_gain_1_s,
                  velocity_gain=settings.robot.velocity_gain)
    dispenser.close_valve(log.tcp_mm[-1], log.tcp_rot[-1][:, 2])  # a late valve lays glue at rest
    return log, dispenser.finish(), demand


def stage_bead(settings: RunSettings, sole, pose: SolePose, deposit, knots_belt: np.ndarray):
    """The bead measured along a reference glue path: ``(BeadReport, path (M, 3) sole frame,
    reference name)``. The reference is the sole's glue path, from the part's geometry and
    independent of the scan: a parametric sole's true one, or a user mesh's from its given rim
    or its own top rim (:func:`cell.sole.load_sole`); the name says which. Only a sole without
    any rim falls back on the scanned knots (said so in the name)."""
    from .geometry import loop_length, resample_loop
    from .quality import measure_deposit

    if sole.glue_path is not None:
        path, normals, inward = sole.glue_path, sole.glue_normal, sole.glue_inward
        reference = REFERENCES.get(sole.rim_source, "true glue path")
    else:
        loop = pose.to_sole(knots_belt)
        path = resample_loop(loop, int(np.ceil(loop_length(loop) / 0.5)))  # every ~0.5 mm
        normals = inward = None
        reference = "scanned knots (no ground truth for this mesh)"
    # the seam: where the cycle starts and ends, knot 0
    report = measure_deposit(deposit, path, surface_normals=normals, inward=inward,
                             model=settings.bead, seam_point_mm=pose.to_sole(knots_belt[:1])[0])
    return report, path, reference


def plan_summary(traj) -> dict:
    """The plan stage's figures: duration, length, peak speed, acceleration and jerk."""
    return {"duration_s": traj.duration, "length_mm": traj.arc_length(),
            "max_speed_mm_s": traj.max_speed(), "max_acceleration_mm_s2": traj.max_acceleration(),
            "jerk_max_mm_s3": traj.max_jerk(),
            "acceleration_step_max_mm_s2": traj.acceleration_steps().max_at_knots()}


class _Stages:
    """Times named stages and reports progress. An error keeps its type and attributes; its
    message gets the stage's name in front and the stage is set as ``exc.stage``. The stages'
    :class:`~cell.errors.CellWarning` warnings are kept as lines in ``warnings``."""

    def __init__(self, progress: bool):
        from tqdm import tqdm

        self.timings: dict[str, float] = {}
        self.warnings: list[str] = []
        self.bar = tqdm(total=len(STAGES), desc="cell", unit="stage", leave=False,
                        disable=not progress)

    @contextlib.contextmanager
    def __call__(self, name: str):
        self.bar.set_description(f"cell: {name}")
        t0 = time.perf_counter()
        try:
            with _warnings.catch_warnings(record=True) as seen:
                _warnings.simplefilter("always", CellWarning)
                yield
            for w in seen:  # others' warnings go on as they came
                if issubclass(w.category, CellWarning):
                    self.warnings.append(str(w.message))
                else:
                    _warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        except CellError as exc:
            if getattr(exc, "stage", None) is None:
                exc.stage = name  # type: ignore[attr-defined]
                exc.args = (f"stage {name!r} failed: {exc}", *exc.args[1:])
            raise
        finally:
            self.timings[name] = time.perf_counter() - t0
        self.bar.update()

    def close(self):
        self.bar.close()


def simulate(settings: RunSettings, world, *, also_knots: tuple[int, ...] = (),
             progress: bool = False, realtime: bool = False) -> CellResult:
    """Run every stage of one cycle in ``world`` and return the results; writes nothing.

    The work is estimated first (:func:`cell.limits.check_run`) and refused above the limits
    before any stage runs. Warnings of the stages (:class:`~cell.errors.CellWarning`: a part that
    does not look like a sole, an absurd plan) become lines of ``CellResult.warnings``.

    Args:
        settings: the run's settings.
        world: an empty :class:`~cell.world.World` (the caller owns and closes it).
        also_knots: more knot counts to extract from the same scan (in ``knot_sets``).
        progress: a progress bar per stage.
        realtime: execute at wall-clock pace (for the GUI).

    Raises:
        LimitError: the cycle would exceed a limit of :mod:`cell.limits`.
        CellError: a stage failed; ``exc.stage`` names it, the message starts with it, and the
            error keeps its own type and attributes (e.g. ``ReachError.index``).
    """
    from .limits import check_run

    if not isinstance(settings, RunSettings):
        raise InputError(f"settings must be RunSettings, got {type(settings).__name__}")
    check_run(settings)
    rng_sole, rng_pose, rng_scan, rng_glue, rng_belt = (
        np.random.default_rng(s) for s in np.random.SeedSequence(settings.seed).spawn(5))
    stage = _Stages(progress)
    st: dict = {}
    try:
        with stage("sole"):
            sole, pose = stage_sole(settings, rng_sole, rng_pose)
            st["sole"] = {"extent_mm": sole.extent_mm.tolist(), "pose": dataclasses.asdict(pose),
                          "spec": dataclasses.asdict(sole.spec) if sole.spec else None,
                          "source": sole.source}
        with stage("scan"):
            belt, body, scan = stage_scan(world, settings, sole, pose, rng_scan)
            st["scan"] = {"points": int(len(scan.points_belt)),
                          "line_spacing_mm": float(scan.line_spacing_mm)}
        with stage("knots"):
            knot_sets = stage_knots(settings, scan.points_belt, (settings.n_knots, *also_knots))
            knots = knot_sets[settings.n_knots]
            st["knots"] = {"n": settings.n_knots, "spacing": settings.knot_spacing}
            if sole.glue_path is not None:
                st["knots"].update(_knot_error(knots.positions, pose.to_belt(sole.glue_path)))
        with stage("plan"):
            belt.move_to(settings.layout.station_x_mm - pose.x_mm)  # sole centred at the station
            # belt -> world is a translation along x: the knots' frames stay as they are
            knots_world = dataclasses.replace(knots, positions=belt.belt_to_world(knots.positions))
            traj = stage_plan(settings, knots_world.positions)
            st["plan"] = plan_summary(traj)
        with stage("ik"):
            motion = None
            obstacles, parts = _scene_of(belt, body, sole, pose)
            if settings.mode == "tracking":  # the plan composed with the belt's motion
                from .tracking import check_not_retimed, plan_tracking

                cyc = plan_tracking(settings, traj, belt.encoder_mm, knots_world, rng=rng_belt)
                arm, jt, start, clearance = stage_ik_tracking(world, cyc.settings, traj,
                                                              cyc.trajectory, cyc.knots,
                                                              obstacles, parts)
                check_not_retimed(jt)
                planned_peaks = None
                motion, st["tracking"] = cyc.motion, cyc.summary()
            else:
                arm, traj, jt, planned_peaks, start, clearance = stage_ik(
                    world, settings, traj, knots_world, obstacles, parts)
            st["ik"] = {"samples": len(jt.t_s),
                        "position_residual_max_mm": float(jt.position_residual_mm.max()),
                        "orientation_residual_max_deg": float(jt.orientation_residual_deg.max()),
                        "joint_velocity_ratio": jt.velocity_ratio,
                        "slowdown": jt.slowdown, "slowed": jt.slowed, "duration_s": jt.duration,
                        "joints": jt.motion_summary(),
                        "start": start.to_dict() if start else {"home_rad": list(arm.home_rad)}}
            if planned_peaks is not None:
                st["ik"]["planned_joint_velocity_ratio"] = float(planned_peaks.velocity_ratio.max())
                st["ik"]["planned_joint_acceleration_ratio"] = float(
                    planned_peaks.acceleration_ratio.max())
            if clearance is not None:
                st["collisions"] = clearance.to_dict()
        with stage("execute"):
            if motion is not None:
                from .execute import torque_demand
                from .tracking import execute_tracking

                log, deposit = execute_tracking(world, settings, arm, jt, traj.arc_length(), belt,
                                                motion, [body], rng_glue, realtime=realtime)
                demand = torque_demand(arm, jt)
            else:
                log, deposit, demand = stage_execute(world, settings, arm, jt, traj.arc_length(),
                                                     [body], rng_glue, realtime=realtime)
            st["execute"] = {k: v for k, v in log.summary().items() if k != "real_time_factor"}
            st["execute"]["torque_ratio_max"] = dict(zip(jt.joint_names, demand.ratio.tolist(),
                                                               strict=True))
            st["glue"] = {"emitted": deposit.emitted_count, "landed": deposit.landed_count,
                          "missed_fraction": deposit.missed_fraction,
                          "preset": settings.glue.preset or "custom",
                          "blob_volume_mm3": deposit.blob_volume_mm3,
                          "underdosed_length_mm": deposit.underdosed_length_mm,
                          "missing_volume_mm3": deposit.missing_volume_mm3}
        with stage("bead"):
            report, path_sole, reference = stage_bead(settings, sole, pose, deposit,
                                                      knots.positions)
            st["bead"] = {"reference": reference, **report.to_dict()}
            st["bead"].pop("model", None)
            if motion is not None:  # a shift along the belt cancels in the signed mean offset
                st["tracking"]["offset_abs_mean_mm"] = float(
                    np.abs(report.offset_mm[report.covered]).mean())
    finally:
        stage.close()
    warnings = list(stage.warnings) + _cycle_warnings(settings, st["plan"]["duration_s"],
                                                      planned_peaks, jt, clearance, log, deposit,
                                                      demand)
    if motion is not None and st["tracking"]["tilt_limited_knots"]:
        warnings.append(tilt_warning(st["tracking"]))
    for w in warnings:  # returned to the caller, who shows them (the CLI: one line each)
        logger.info(w)
    return CellResult(settings, sole, pose, scan, knots, knot_sets, traj, jt, log, deposit, report,
                      reference, path_sole, arm, body, np.stack([belt.belt_lo, belt.belt_hi]), st,
                      _headline(st), tuple(warnings),
                      dict(stage.timings), belt_motion=motion)


# -- the run folder ---------------------------------------------------------------------------
FILE_FRAMES = {
    "settings": "-", "sole_mesh": "sole", "sole_rim": "sole", "sole_glue_path": "sole",
    "sole_json": "sole", "cloud": "belt", "cloud_settings": "belt", "knots": "belt",
    "trajectory": "world", "joints": "joint space", "joints_info": "world (robot base pose)",
    "tracking": "world", "droplets": "world", "replay": "world", "video": "world",
    "bead": "sole (arc length along the reference glue path)", "summary": "-", "report": "-",
}
"""The frame of every file of a run folder (``knots_<n>`` are in the belt frame too)."""


def write_run(res: CellResult, out_dir: str | os.PathLike, *, world=None, figures: bool = True,
              replay: bool = True, write_timings: bool = True) -> dict:
    """Write a cycle's run folder into ``out_dir`` (an existing empty folder).

    Args:
        res: from :func:`simulate`.
        out_dir: the folder.
        world: the world the cycle ran in, still open: needed only for the PyBullet top view of
            the bead (skipped without it).
        figures: write the PNG figures.
        replay: write ``replay.html``, the 3-D replay of the cycle (:mod:`cell.replay`).
        write_timings: put stage wall times into ``summary.json`` and the report (off for the
            dataset, whose files depend on the seed only).

    Returns:
        {name: path} of the files written.
    """
    from .export import side_path
    from .planner import plot_trajectory
    from .quality import plot_bead_profile, render_bead_top_view
    from .replay import write_droplets_csv, write_replay

    out = Path(out_dir)
    s = res.settings
    files: dict[str, Path] = {}
    files["settings"] = write_json(out / "settings.json", {"settings": s.to_dict()})
    files.update({f"sole_{k}": Path(v) for k, v in res.sole.save(out).items()})
    files["cloud"], files["cloud_settings"] = res.scan.save(out / "cloud.ply", frame="belt")
    files["knots"] = res.knots.to_csv(out / "knots.csv")
    for n, k in res.knot_sets.items():
        if n != s.n_knots:
            files[f"knots_{n}"] = k.to_csv(out / f"knots_{n}.csv")
    files["trajectory"] = res.trajectory.to_csv(out / "trajectory.csv", s.rate_hz)
    files["joints"] = _write_joints(out / "joints.csv", res)
    files["joints_info"] = side_path(files["joints"])
    files["tracking"] = _write_tracking(out / "tracking.csv", res.tracking)
    # the bead's figures and what a user must know about how it was laid
    files["bead"] = write_json(out / "bead.json", {**res.bead.to_dict(),
                                                   "warnings": list(res.warnings)})
    files["droplets"] = write_droplets_csv(out / "droplets.csv", res.deposit.points_mm,
                                           res.deposit.land_times_s)
    if replay:
        files["replay"] = write_replay(out / "replay.html", replay_scene(res))
    if figures:
        truth = res.pose.to_belt(res.sole.glue_path) if res.sole.glue_path is not None else None
        files["sole_knots_png"] = _plot_knots(res.scan.points_belt, res.knots.positions, truth,
                                              out / "sole_knots.png")
        files["trajectory_png"] = plot_trajectory(res.trajectory, out / "trajectory.png",
                                                  rate_hz=s.rate_hz)
        files["bead_profile_png"] = plot_bead_profile(res.bead, out / "bead_profile.png")
        if world is not None:
            world.set_pose(res.arm.body, (0.0, 0.0, -5000.0))  # out of the camera's view
            enc = s.layout.station_x_mm - res.pose.x_mm
            world_path = res.pose.to_belt(res.bead_path_mm) + [enc, 0.0, 0.0]
            drops = res.deposit.points_mm
            if res.belt_motion is not None:  # a tracked sole rode on: back to the station
                world.set_pose(res.sole_body, res.pose.translation_mm + [enc, 0.0, 0.0],
                               res.pose.quaternion_xyzw)
                drops = res.pose.to_belt(res.deposit.points_body_mm) + [enc, 0.0, 0.0]
            files["bead_top_png"] = render_bead_top_view(
                world, res.sole_body, drops, out / "bead_top.png", glue_path_mm=world_path)
    frames = {k: FILE_FRAMES.get(k, "belt" if k.startswith("knots_") else "-") for k in files}
    doc = {"headline": res.summary, "warnings": list(res.warnings), "stages": res.stages,
           "files": {k: {"path": p.name, "frame": frames[k]} for k, p in files.items()}}
    if write_timings:
        doc["timings_s"] = dict(res.timings_s)
        doc["real_time_factor"] = res.tracking.real_time_factor
    files["summary"] = write_json(out / "summary.json", doc)
    files["report"] = _write_report(out, res, frames, files, write_timings)
    return files


def replay_scene(res: CellResult):
    """The 3-D replay's scene of a cycle (world frame at the station): a
    :class:`cell.replay.ReplayScene`."""
    from .replay import ReplayScene

    s = res.settings
    shift = np.array([s.layout.station_x_mm - res.pose.x_mm, 0.0, 0.0])  # belt -> world
    t = res.trajectory.times(s.rate_hz)
    pos, vel, _ = res.trajectory.sample(t)
    lo, hi = res.belt_box_mm
    stand = np.asarray(s.layout.stand_size_mm, dtype=float)
    width = res.bead.width_stats.get("mean", 3.0) if res.bead.coverage > 0 else 3.0
    drops, moving = res.deposit.points_mm, {}
    if res.belt_motion is not None:  # tracked: the sole and its glue ride the belt past the arm
        drops = res.pose.to_belt(res.deposit.points_body_mm) + shift
        moving = dict(belt_t_s=res.belt_motion.t_s, belt_x_mm=res.belt_motion.true_mm - shift[0])
    return ReplayScene(
        belt_centre_mm=(lo + hi) / 2, belt_size_mm=hi - lo,
        sole_vertices_mm=res.pose.to_belt(res.sole.vertices) + shift, sole_faces=res.sole.faces,
        path_mm=pos, path_speed_mm_s=np.linalg.norm(vel, axis=1),
        urdf=str(res.arm.urdf), joint_names=res.joints.joint_names, t_s=res.joints.t_s,
        q_rad=res.joints.q_rad, base_position_mm=res.arm.base_position_mm,
        base_orientation_xyzw=res.arm.base_orientation_xyzw,
        cloud_mm=res.scan.points_belt + shift, knots_mm=res.knots.positions + shift,
        box_centres_mm=np.asarray([s.layout.base_position_mm]) - [0.0, 0.0, stand[2] / 2],
        box_sizes_mm=stand[None], box_quats_xyzw=np.asarray([s.layout.base_orientation_xyzw]),
        droplets_mm=drops, droplet_t_s=res.deposit.land_times_s,
        droplet_radius_mm=float(width) / 2, title=f"SoleCell run (seed {s.seed})", **moving)


def run_cell(settings: RunSettings, out_dir: str | os.PathLike, *, gui: bool = False,
             progress: bool = False, write_timings: bool = True, figures: bool = True,
             replay: bool = True, also_knots: tuple[int, ...] = (),
             force: bool = False, video: str | None = None) -> CellResult:
    """Run one cell cycle and write its run folder.

    The folder is built as a hidden sibling (``.NAME.partial-PID``) and renamed into place
    when every stage and file is done: ``out_dir`` either holds a complete run or does not exist
    (an error or an interruption, SIGINT or SIGTERM, removes the sibling; siblings of processes
    killed outright are removed by the next run into ``out_dir``, :mod:`cell.runfolder`).
    Everything that can be checked before the first stage is: the settings, the display for the
    GUI, the output folder, the work's size (:func:`cell.limits.check_run`).

    Args:
        settings: the run's settings.
        out_dir: the run folder; must not exist unless ``force``.
        gui: show the PyBullet GUI (real-time execution) instead of DIRECT mode.
        progress: show a progress bar per stage.
        write_timings: put stage wall times into ``summary.json`` and the report (the dataset
            turns this off so that sample files depend on the seed only).
        figures: write the PNG figures.
        replay: write ``replay.html`` (the 3-D replay, :mod:`cell.replay`).
        also_knots: more knot counts to extract from the same scan (``knots_<n>.csv``).
        force: replace ``out_dir`` if it is a run folder (:func:`cell.runfolder.is_run_folder`;
            never any other folder); the old run stays whole until the new one is complete.
        video: ``"mp4"`` or ``"gif"``: also render ``cycle.mp4`` / ``cycle.gif``
            (:mod:`cell.video`, headless TinyRenderer).

    Returns:
        CellResult, with ``out_dir`` and ``files`` set.

    Raises:
        OutputExistsError: ``out_dir`` exists and ``force`` is false.
        OutputError: ``out_dir`` is not a run folder, or cannot be made there.
        LimitError: the cycle would exceed a limit of :mod:`cell.limits`.
        SimulationError: ``gui`` without a display.
        CellError: a stage failed (``exc.stage`` names it); nothing is left under ``out_dir``.
    """
    import shutil

    from .io import os_error
    from .limits import check_run
    from .runfolder import check_replaceable, clean_stale, partial_path, replace_folder
    from .world import World, check_display

    if not isinstance(settings, RunSettings):
        raise InputError(f"settings must be RunSettings, got {type(settings).__name__}")
    if video is not None:
        from .video import check_video

        check_video(video)  # before the cycle: a missing encoder costs nothing
    out = Path(out_dir)
    check_replaceable(out, force)
    check_run(settings)
    if gui:
        check_display()
    tmp = partial_path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        clean_stale(out)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
    except OSError as exc:
        raise os_error(exc, out) from None
    try:
        with World(gui=gui) as world:
            res = simulate(settings, world, also_knots=also_knots, progress=progress,
                           realtime=gui)
            if video is not None:  # before write_run moves the arm out of the camera's view
                from .video import write_cycle_video

                vid = write_cycle_video(world, res, tmp / f"cycle.{video}")
            files = write_run(res, tmp, world=world, figures=figures, replay=replay,
                              write_timings=write_timings)
            if video is not None:
                files["video"] = vid
        replace_folder(tmp, out, force=force)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dataclasses.replace(res, out_dir=out, files={k: out / p.name for k, p in files.items()})


CHATTER_FRACTION = 0.05
"""Measured TCP speed off the plan by more than this fraction of the plan's top speed: a warning
(servo chatter, or motors that cannot follow)."""


def _cycle_warnings(settings: RunSettings, planned_s: float, planned_peaks, jt, clearance, log,
                    deposit, demand) -> list[str]:
    """One line per thing a user must know about a finished cycle: re-timing (the joint limit
    that needed it), clearances under the warning distance, the TCP speed off the plan (servo
    chatter, or motors at their torque limits: named), pump saturation."""
    from .execute import SPEED_WINDOW_S

    out = []
    motors = demand.warnings(jt.joint_names)
    if jt.slowed and planned_peaks is not None:
        j, kind = planned_peaks.worst
        ratio = (planned_peaks.velocity_ratio if kind == "velocity"
                 else planned_peaks.acceleration_ratio)[j]
        out.append(f"re-timed: the plan broke the joint limits (joint '{jt.joint_names[j]}' "
                   f"at {100 * ratio:.1f} % of its {kind} limit); re-timed within every "
                   f"limit: {planned_s:.3f} s -> {jt.duration:.3f} s ({jt.slowdown:.3f}x)")
    elif jt.slowed:
        out.append(f"re-timed: the joints' velocity limits slowed the plan by {jt.slowdown:.3f}x "
                   f"(planned {planned_s:.3f} s, executed {jt.duration:.3f} s)")
    if clearance is not None:
        out += clearance.warnings()
    dev = log.speed_deviation
    if dev.size and dev.max() > CHATTER_FRACTION:
        k = int(np.argmax(dev))
        often = float(np.mean(dev > CHATTER_FRACTION))
        # off the plan most of the time: the servos shake; at moments: look at the motors
        why = ("motors at their torque limits (below)" if motors and often < 0.1 else
               "servo chatter: try other servo gains (robot.position_gain_1_s, "
               "robot.velocity_gain)")
        out.append(f"TCP speed: the measured TCP speed is off the plan by up to "
                   f"{100 * dev[k]:.0f} % of its top speed at t = {log.t_s[k]:.3f} s "
                   f"({100 * often:.1f} % of the time over "
                   f"{100 * CHATTER_FRACTION:.0f} %, speeds averaged over "
                   f"{1000 * SPEED_WINDOW_S:.0f} ms): {why}")
    out += motors
    if deposit.underdosed_length_mm > 0:
        g, short = settings.glue, deposit.missing_volume_mm3
        out.append(f"pump saturated: speed-synchronised flow held at its cap "
                   f"({g.max_flow_factor:g}x nominal, above "
                   f"{g.max_flow_factor * settings.speed_mm_s:g} mm/s) over "
                   f"{deposit.underdosed_length_mm:.1f} mm of the path: {short:.1f} mm³ of "
                   f"glue short ({100 * short / (deposit.emitted_volume_mm3 + short):.1f} %)")
    return out


def _knot_error(knots_belt: np.ndarray, truth_belt: np.ndarray) -> dict:
    """Distance from each knot to the true glue path (a dense closed polyline), mm."""
    from .geometry import distance_to_loop

    d = distance_to_loop(knots_belt, truth_belt)
    return {"error_mean_mm": float(d.mean()), "error_max_mm": float(d.max())}


def _write_joints(path: Path, res: CellResult) -> Path:
    """``joints.csv`` with the glue flow command per sample and its side ``joints.json``."""
    from .export import controller_info, flow_command, robot_name, write_joints_csv

    s, jt, arm = res.settings, res.joints, res.arm
    speed = np.linalg.norm(np.gradient(jt.tcp_mm, jt.t_s, axis=0), axis=1)
    flow = flow_command(dataclasses.replace(s.glue, nominal_speed_mm_s=s.speed_mm_s), speed)
    info = controller_info(jt, robot=robot_name(arm.urdf), urdf=arm.urdf, tool_link=arm.tool_link,
                           tcp_offset_mm=s.robot.tcp_offset_mm, tcp_rpy_deg=s.robot.tcp_rpy_deg,
                           base_position_mm=arm.base_position_mm,
                           base_orientation_xyzw=arm.base_orientation_xyzw, flow=True,
                           extra={"source": "solecell run", "tcp_path": "trajectory.csv"})
    return write_joints_csv(path, jt, flow_mm3_s=flow, info=info)


def _write_tracking(path: Path, log) -> Path:
    from .io import write_csv

    cols = ["t_s", "x_mm", "y_mm", "z_mm", "cmd_x_mm", "cmd_y_mm", "cmd_z_mm", "speed_mm_s",
            "error_mm"]
    data = np.column_stack([log.t_s, log.tcp_mm, log.cmd_mm, log.speed_mm_s, log.error_mm])
    return write_csv(path, cols, data, fmt="%.6f")


def _plot_knots(cloud_belt, knots_belt, truth_belt, path) -> Path:
    from .plots import figure, save_figure

    fig, ax = figure(figsize=(11, 5))
    pts = cloud_belt[cloud_belt[:, 2] > 1.0]
    pts = pts[:: max(1, len(pts) // 60_000)]
    sc = ax.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], s=0.2, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="z [mm]")
    if truth_belt is not None:
        ax.plot(*np.vstack([truth_belt, truth_belt[:1]])[:, :2].T, "w-", lw=0.8, label="true glue path")
    ax.plot(*np.vstack([knots_belt, knots_belt[:1]])[:, :2].T, "r.-", ms=4, lw=0.6, label="knots")
    step = max(1, len(knots_belt) // 20)
    for i in range(0, len(knots_belt), step):
        ax.annotate(str(i), knots_belt[i, :2], fontsize=7, color="r",
                    textcoords="offset points", xytext=(3, 3))
    ax.set(aspect="equal", xlabel="belt x [mm]", ylabel="belt y [mm]",
           title=f"scanned sole (belt frame) and {len(knots_belt)} knots")
    ax.legend(fontsize=8, loc="upper right")
    return save_figure(fig, path)


def _headline(st: dict) -> dict:
    """The numbers a person looks at first; the cycle time is the executed one."""
    h: dict = {"knots": st["knots"]["n"]}
    if "error_mean_mm" in st["knots"]:
        h["knot_error_mean_mm"] = st["knots"]["error_mean_mm"]
        h["knot_error_max_mm"] = st["knots"]["error_max_mm"]
    h["cycle_time_s"] = st["ik"]["duration_s"]
    h["planned_cycle_time_s"] = st["plan"]["duration_s"]
    joints = st["ik"]["joints"]
    h["joint_limit_ratio"] = max(joints["velocity_ratio"], joints.get("acceleration_ratio", 0.0))
    h["joint_acceleration_max_rad_s2"] = max(joints["max_acceleration_rad_s2"].values())
    h["joint_jerk_max_rad_s3"] = max(joints["max_jerk_rad_s3"].values())
    h["path_length_mm"] = st["plan"]["length_mm"]
    h["jerk_max_mm_s3"] = st["plan"]["jerk_max_mm_s3"]
    h["acceleration_step_max_mm_s2"] = st["plan"]["acceleration_step_max_mm_s2"]
    h["tracking_error_mean_mm"] = st["execute"]["error_mean_mm"]
    h["tracking_error_max_mm"] = st["execute"]["error_max_mm"]
    h["tcp_speed_error_max"] = st["execute"]["speed_error_max"]  # fraction of the plan's top
    if "collisions" in st:  # None: nothing came within the warning distance
        found = [v["mm"] for v in st["collisions"]["min_clearance_mm"].values() if v["mm"] is not None]
        h["clearance_min_mm"] = min(found) if found else None
    bead = st["bead"]
    h["bead_reference"] = bead["reference"]
    h["coverage"] = bead["coverage"]
    h["gaps_count"] = bead["gaps_count"]
    w = bead["width_mm"]  # away from the seam
    h["width_mean_mm"] = w["mean"]
    h["width_std_mm"] = w["std"]
    h["width_p1_mm"] = w.get("p1")
    h["width_p99_mm"] = w.get("p99")
    h["width_max_deviation_mm"] = w.get("max_deviation")
    h["width_range_mm"] = w.get("range")
    h["width_max_deviation_all_mm"] = bead["width_all_bins_mm"].get("max_deviation")
    seam = bead.get("seam") or {}
    h["seam_excess_volume_mm3"] = seam.get("excess_volume_mm3")
    h["seam_max_width_mm"] = seam.get("max_width_mm")
    h["seam_extent_mm"] = seam.get("extent_mm")
    h["underdosed_length_mm"] = bead["pump_saturation"]["underdosed_length_mm"]
    h["offset_mean_mm"] = bead["offset_mm"]["mean"]
    h["glue_missed_fraction"] = bead["glue_missed_fraction"]
    return h


def _write_report(out: Path, res: CellResult, frames: dict, files: dict, timings: bool) -> Path:
    s = res.settings
    sole = f"mesh {s.mesh}" if s.mesh else (
        "random sole (from the seed)" if s.random_sole else f"EU {s.sole.size_eu:g} {s.sole.side}")
    lines = [
        "# SoleCell run", "",
        f"{sole}; {s.n_knots} knots ({s.knot_spacing} spacing); beta = {s.beta:g}; "
        f"timing {s.timing} ({s.closed}); "
        f"limits {s.v_max_mm_s:g} mm/s, {s.a_max_mm_s2:g} mm/s²; speed {s.speed_mm_s:g} mm/s; "
        f"glue {s.glue.flow_mode}, {s.glue.flow_mm3_s:g} mm³/s, dispenser physics "
        f"{s.glue.preset or 'custom'}; seed {s.seed}.", "",
        "Bead widths are taken away from the seam (where the cycle starts and ends, "
        f"+-{s.bead.seam_window_mm:g} mm); the seam has its own figures (`seam_*`).", ""]
    lines += [f"**Warning:** {w}" for w in res.warnings] + ([""] if res.warnings else [])
    lines += ["| headline | value |", "| --- | --- |"]
    for k, v in res.summary.items():
        lines.append(f"| {k} | {v:.4g} |" if isinstance(v, float) else
                     f"| {k} | {'-' if v is None else v} |")
    lines += ["", "## Joints", "", _joint_table(res.stages["ik"]["joints"])]
    if timings:
        lines += ["", "| stage | wall time [s] |", "| --- | --- |"]
        lines += [f"| {k} | {v:.2f} |" for k, v in res.timings_s.items()]
    if "replay" in files:
        lines += ["", f"3-D replay: open [`{files['replay'].name}`]({files['replay'].name}) in a "
                  "browser (offline, one file)."]
    figs = [("Sole, scan and knots", "sole_knots_png", "knots"),
            ("Trajectory", "trajectory_png", "trajectory"),
            ("Bead", "bead_top_png", "bead top view"),
            ("", "bead_profile_png", "width and offset along the path, the seam marked")]
    for title, key, alt in figs:
        if key in files:
            lines += ["", f"## {title}" if title else "", "", f"![{alt}]({files[key].name})"]
    lines += ["", "## Files", "", "| file | frame |", "| --- | --- |"]
    lines += [f"| `{files[k].name}` | {frames[k]} |" for k in files if k in frames]
    lines += ["| `summary.json` | - |", "| `report.md` | - |", "",
              "Reproduce with `solecell run --config settings.json --out NEW`.", ""]
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text("\n".join(lines))
    return out / "report.md"


def _joint_table(joints: dict) -> str:
    """The report's table of peak joint velocity, acceleration and jerk against the limits."""
    acc_lim = joints.get("acceleration_limit_rad_s2", {})
    rows = ["| joint | max \\|q̇\\| [rad/s] | limit | max \\|q̈\\| [rad/s²] | limit | "
            "max jerk [rad/s³] |", "| --- | --- | --- | --- | --- | --- |"]
    for name, v in joints["max_velocity_rad_s"].items():
        rows.append(f"| {name} | {v:.3g} | {joints['velocity_limit_rad_s'][name]:.3g} | "
                    f"{joints['max_acceleration_rad_s2'][name]:.3g} | "
                    f"{acc_lim.get(name, float('nan')):.3g} | {joints['max_jerk_rad_s3'][name]:.3g} |")
    return "\n".join(rows)


def __getattr__(name: str):
    """``dataset_sample``: the name the dataset's sample function had, now
    :func:`cell.datasample.cell_sample` (imported on first use: it needs this module)."""
    if name == "dataset_sample":
        from .datasample import cell_sample

        return cell_sample
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
