"""``solecell robot``: a TCP trajectory -> joint trajectory within the joint limits -> execution.

TRAJ.csv needs ``t_s,x_mm,y_mm,z_mm`` (``vx_mm_s,vy_mm_s,vz_mm_s`` are used when present; a
``knot_phase`` column, the fractional knot index of each sample, too). KNOTS.csv gives the knot
frames ``x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz`` for the nozzle orientation (splined along the path);
without it the nozzle points straight down.

Frames: a file inside a run folder has the frame its ``summary.json`` gives it (a run's
trajectory.csv is in the world frame, its knots.csv in the belt frame, carried to the station
with the run's sole pose); the run's settings (station, arm, stand-off, tilt, lead, glue, limits)
are used too unless given here. A file elsewhere is in the frame ``--frame`` says: ``sole`` (the
default: a sole lying centred at the robot station, cell.station.CellLayout) or ``world``. A
frame that cannot be carried to the world frame is refused, naming it.

The joint trajectory holds the URDF's joint velocity limits and the joint acceleration limits
(the robot profile's, else 10 rad/s^2): a trajectory that would break one is re-timed along the
same path within every limit, never faster than given (``--joint-limits retime``, the default),
or refused naming the joint and the sample (``stop``). The output is ``--format csv``: JOINTS.csv
(``t_s``, ``<joint>_rad``, ``<joint>_rad_s``, ``<joint>_rad_s2``, ``flow_mm3_s``) with
JOINTS.json beside it (robot, tool link, TCP offset, base pose, frame); or ``ros2bag``: a
ROS 2 bag folder (trajectory_msgs/JointTrajectory, nav_msgs/Path, the glue flow; needs
``pip install solecell[ros]``).
"""

from __future__ import annotations

import json
from pathlib import Path

from ._common import nonnegative_float, positive_float

KNOT_COLUMNS = ("x_mm", "y_mm", "z_mm", "tx", "ty", "tz", "nx", "ny", "nz")
FRAMES = ("sole", "world")
"""Frames a file outside a run folder may be declared in (``--frame``)."""


HELP = "joint trajectory (IK, joint limits) and PyBullet execution of a TCP trajectory on the station's arm"
"""The line ``solecell --help`` shows for ``robot``."""


def add_parser(subparsers) -> None:
    from ..export import EXPORT_FORMATS
    from ..jointlimits import JOINT_LIMIT_ACTIONS

    p = subparsers.add_parser(
        "robot", help=HELP,
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("traj", metavar="TRAJ.csv", help="task-space TCP trajectory (mm)")
    p.add_argument("-o", "--out", required=True, metavar="JOINTS",
                   help="joint trajectory to write: a CSV (and its .json), or a bag folder")
    p.add_argument("--format", choices=EXPORT_FORMATS, default="csv",
                   help="csv (JOINTS.csv + JOINTS.json) or ros2bag (a ROS 2 bag folder)")
    p.add_argument("--knots", metavar="KNOTS.csv",
                   help="knot frames (x_mm..z_mm, tx..tz, nx..nz) for the nozzle orientation")
    p.add_argument("--frame", choices=FRAMES,
                   help="frame of TRAJ.csv and KNOTS.csv outside a run folder (default sole)")
    p.add_argument("--tilt", type=float, metavar="DEG",
                   help="nozzle tilt toward the inside of the loop, degrees (needs --knots)")
    p.add_argument("--lead", type=float, metavar="DEG",
                   help="nozzle lead (+) / lag (-) angle along the travel, degrees (needs --knots)")
    p.add_argument("--standoff", type=nonnegative_float, metavar="MM",
                   help="keep the nozzle tip this far back from the path along its axis "
                        "(default 0, or the run's)")
    p.add_argument("--urdf", metavar="PATH", help="another arm URDF (default: the built-in arm)")
    p.add_argument("--tool-link", metavar="NAME",
                   help="the URDF's TCP link (default 'tcp'; required with --urdf)")
    p.add_argument("--joint-limits", choices=JOINT_LIMIT_ACTIONS,
                   help="a trajectory breaking a joint limit is re-timed within every limit "
                        "(retime, the default) or refused naming the joint and sample (stop)")
    p.add_argument("--a-max", type=positive_float, metavar="MM_S2",
                   help="TCP acceleration limit for re-timing [mm/s^2] (default: the run's, "
                        "else the trajectory's own peak)")
    p.add_argument("--method", choices=("dls", "pybullet"), default="dls",
                   help="IK method (default: dls, the faster)")
    p.add_argument("--gui", action="store_true", help="watch in the PyBullet GUI (real time)")
    p.add_argument("--force", action="store_true", help="overwrite the output")
    p.set_defaults(func=run)


def _run_folder(path: Path):
    """(settings, frame of ``path``, sole pose) if ``path`` is a file of a run folder, else
    None. A run folder is recognised by its ``summary.json`` listing the file."""
    from ..cellrun import RunSettings
    from ..conveyor import SolePose
    from ..errors import InputError

    summary = path.parent / "summary.json"
    if not summary.is_file() or not (path.parent / "settings.json").is_file():
        return None
    try:
        doc = json.loads(summary.read_text())
        files = {v["path"]: v["frame"] for v in doc["files"].values()}
        pose = SolePose(**doc["stages"]["sole"]["pose"])
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{summary}: not a run's summary ({exc})") from None
    if path.name not in files:
        return None
    return RunSettings.from_json(path.parent / "settings.json"), files[path.name], pose


def _to_world(name: str, path: Path, frame_opt, layout, points, rot_or_vec=()):
    """Carry points (and direction arrays, which only rotate) to the world frame; returns
    (frame, points, *directions)."""
    from ..errors import InputError

    run = _run_folder(path)
    if run is not None:
        settings, frame, pose = run
        if frame_opt is not None and frame_opt != frame:
            raise InputError(f"{name} {path} is in the {frame} frame (its run's summary.json), "
                             f"not '{frame_opt}' as --frame says")
        if frame == "world":
            return frame, points, *rot_or_vec
        if frame == "belt":  # belt -> world at the station: the run's encoder there
            shift = [settings.layout.station_x_mm - pose.x_mm, 0.0, 0.0]
            return frame, points + shift, *rot_or_vec
        raise InputError(f"{name} {path} is in the '{frame}' frame (its run's summary.json): "
                         "give a TCP trajectory in the world, belt or sole frame")
    frame = frame_opt or "sole"
    if frame == "world":
        return frame, points, *rot_or_vec
    return frame, layout.sole_to_world(points), *rot_or_vec  # no yaw: directions unchanged


def _knot_arc_lengths(path, t, knots_w, phase):
    """Arc length along the path of each knot, and the loop's length if the trajectory comes
    back to knot 0 (None otherwise), from the samples' fractional knot index."""
    import numpy as np

    from ..errors import InputError
    from ..geometry import project_to_loop
    from ..toolframes import path_arc_length

    n = len(knots_w)
    if phase is None:  # the nearest spot on the closed knot polygon, unwrapped along the path
        pos = path(t - t[0])
        _, seg, frac = project_to_loop(pos, knots_w)
        phase = np.unwrap(seg + frac, period=n)
        phase -= n * np.round(phase[0] / n)
    phase = np.maximum.accumulate(phase)
    s = path_arc_length(path, t - t[0])
    covered = np.arange(n)[(np.arange(n) >= phase[0] - 1e-6) & (np.arange(n) <= phase[-1] + 1e-6)]
    if len(covered) < min(n, 2):
        raise InputError(f"the trajectory passes {len(covered)} of the {n} knots of KNOTS.csv")
    s_knots = np.interp(covered, phase, s)
    if not np.all(np.diff(s_knots) > 0):
        k = int(np.flatnonzero(np.diff(s_knots) <= 0)[0]) + 1
        raise InputError(f"the trajectory does not run along the knots in order (knot {covered[k]})")
    loop = float(np.interp(n, phase, s)) if phase[-1] >= n - 1e-6 else None
    return covered, s_knots, loop


IK_SPACING_MM, IK_SPACING_SAMPLES = 0.25, 20


def _ik_grid(path):
    """The samples IK is solved at: about every 0.25 mm of path (at most 20 samples apart),
    first and last. Not every sample: the joint path is the C2 spline through the IK
    solutions, and their residuals (~1e-5 mm) at 1 kHz samples 0.05 mm apart would be curvature
    of ~10 rad/s^2 on the wrist (measured: 10.1 rad/s^2 peak on joint 6 at 50 mm/s from every
    sample, 5.5 from this grid, where it is now the start's ramp at 1000 mm/s^2)."""
    import numpy as np

    from ..toolframes import path_arc_length

    u = path.params
    s = path_arc_length(path, u)
    pick = np.searchsorted(s, np.arange(0.0, s[-1], IK_SPACING_MM))
    pick = np.union1d(pick, np.arange(0, len(u), IK_SPACING_SAMPLES))
    return u[np.union1d(np.clip(pick, 0, len(u) - 1), [len(u) - 1])]


def run(args) -> int:
    import dataclasses
    import sys

    import numpy as np

    from ..arm import DEFAULT_URDF, check_reach
    from ..cellrun import RunSettings
    from ..checks import check_increasing
    from ..errors import InputError, OutputExistsError, ReachError
    from ..execute import execute
    from ..export import (
        controller_info,
        flow_command,
        robot_name,
        side_path,
        write_joints_csv,
        write_ros2_bag,
    )
    from ..io import check_writable, read_csv
    from ..jointlimits import (
        MAX_RETIME,
        check_joint_limits,
        joint_peaks,
        sample_joints,
        sampled_path,
        solve_joint_path,
    )
    from ..limits import MAX_SAMPLES, check_cycle
    from ..planner import sample_times
    from ..plausible import check_path_on_knots
    from ..station import load_profile
    from ..timing import Limits, PhasePlane, UniformScale, phase_plane
    from ..toolframes import nozzle_down, nozzle_frames, offset_along_tool, path_arc_length
    from ..world import World

    traj_path = Path(args.traj)
    if args.format == "csv":
        check_writable(args.out, args.force)
        check_writable(side_path(args.out), args.force)
    elif Path(args.out).exists() and not args.force:
        raise OutputExistsError(args.out)
    if args.urdf and not args.tool_link:
        raise InputError("--urdf needs --tool-link NAME (the link whose frame is the TCP)")
    if (args.tilt or args.lead) and not args.knots:
        raise InputError("--tilt and --lead need --knots (the knot frames give the normals)")
    run_info = _run_folder(traj_path)
    s = run_info[0] if run_info else RunSettings()
    layout = s.layout

    cols = read_csv(traj_path, ("t_s", "x_mm", "y_mm", "z_mm"))
    t = cols["t_s"]
    pos = np.column_stack([cols["x_mm"], cols["y_mm"], cols["z_mm"]])
    if len(t) > MAX_SAMPLES:
        raise InputError(f"{traj_path}: {len(t)} samples; at most {MAX_SAMPLES:.0e} "
                         "(cell.limits.MAX_SAMPLES)")
    try:
        check_increasing(t, "t_s")
    except InputError as exc:
        raise InputError(f"{traj_path}: {exc}") from None
    check_cycle(float(t[-1] - t[0]), "t_s")
    vel = (np.column_stack([cols[c] for c in ("vx_mm_s", "vy_mm_s", "vz_mm_s")])
           if all(c in cols for c in ("vx_mm_s", "vy_mm_s", "vz_mm_s")) else None)
    frame, pos_w = _to_world("TRAJ.csv", traj_path, args.frame, layout, pos)
    path = sampled_path(t, pos_w, vel)  # parameter: the samples' own time from 0
    standoff = s.standoff_mm if args.standoff is None and run_info else (args.standoff or 0.0)

    if args.knots:
        k = read_csv(args.knots, KNOT_COLUMNS)
        knots, tangents, normals = (np.column_stack([k[c] for c in KNOT_COLUMNS[i:i + 3]])
                                    for i in (0, 3, 6))
        kframe, knots_w = _to_world("KNOTS.csv", Path(args.knots), args.frame, layout, knots)
        used, s_knots, loop = _knot_arc_lengths(path, t, knots_w, cols.get("knot_phase"))
        frames = nozzle_frames(normals[used], tangents[used], s_knots, loop_mm=loop,
                               tilt_deg=s.tilt_deg if args.tilt is None else args.tilt,
                               lead_deg=s.lead_deg if args.lead is None else args.lead,
                               smoothing_mm=s.joints.normal_smoothing_mm,
                               max_tilt_deg=s.joints.max_tilt_deg)

        def rotations(uu):
            return frames(path_arc_length(path, uu))
    else:
        knots_w = None

        def rotations(uu):
            return nozzle_down(len(np.atleast_1d(uu)))

    origin = layout.sole_to_world(np.zeros((1, 3)))[0]  # the sole frame's, z = 0 on the belt
    check_path_on_knots(pos_w - origin, None if knots_w is None else knots_w - origin,
                        str(traj_path))

    def tcp(uu):
        rot = rotations(uu)
        return offset_along_tool(path(uu), rot, standoff), rot

    profile = s.robot
    if args.urdf:
        profile = dataclasses.replace(profile, urdf=args.urdf, tool_link=args.tool_link,
                                      home_rad=None, joint_acceleration_limit_rad_s2=None)
    elif args.tool_link:
        profile = dataclasses.replace(profile, tool_link=args.tool_link)
    on_limit = args.joint_limits or s.joints.on_limit
    with World(gui=args.gui) as world:
        if args.gui:
            conveyor = DEFAULT_URDF.parent / "conveyor.urdf"
            if conveyor.is_file():
                world.load_urdf(conveyor)
        arm = load_profile(world, profile, layout)
        if knots_w is not None:
            check_reach(arm, knots_w, what="knot")
        grid = _ik_grid(path)
        joints = solve_joint_path(arm, grid, tcp, progress=sys.stderr.isatty(),
                                  acceleration_limit=profile.joint_acceleration_limit_rad_s2)
        u = path.params
        given = UniformScale(1.0, float(u[-1]))  # the trajectory's own timing
        peaks = joint_peaks(joints, given)
        law: UniformScale | PhasePlane = given
        times = t - t[0]
        if peaks.ratio > 1.0 + 1e-6:
            if on_limit == "stop":
                check_joint_limits(joints, given, 1.0 / float(np.median(np.diff(t))))
            speed = np.linalg.norm(path.evaluate(u, order=1)[1], axis=1)
            a_max = args.a_max or (s.a_max_mm_s2 if run_info else None)
            if a_max is None:  # the trajectory's own peak TCP acceleration
                a_max = float(np.linalg.norm(path.evaluate(u)[2], axis=1).max())
            law = phase_plane(path, Limits(max(float(speed.max()), 1e-9), a_max),
                              joints=joints, max_rate=1.0)
            if law.duration > MAX_RETIME * given.duration:
                j, kind = peaks.worst
                raise ReachError(f"joint '{joints.joint_names[j]}' needs the trajectory "
                                 f"{law.duration / given.duration:.0f}x slower to hold its "
                                 f"{kind} limit: the path passes a singularity or the IK "
                                 "changed branch", reason=f"joint {kind}")
            times = sample_times(law.duration, 1.0 / float(np.median(np.diff(t))))
        jt = sample_joints(arm, joints, law, times, tcp, slowdown=law.duration / given.duration)
        speed = np.linalg.norm(np.gradient(jt.tcp_mm, jt.t_s, axis=0), axis=1)
        flow = flow_command(dataclasses.replace(s.glue, nominal_speed_mm_s=s.speed_mm_s), speed)
        info = controller_info(
            jt, robot=robot_name(arm.urdf), urdf=arm.urdf, tool_link=arm.tool_link,
            tcp_offset_mm=profile.tcp_offset_mm, tcp_rpy_deg=profile.tcp_rpy_deg,
            base_position_mm=arm.base_position_mm, base_orientation_xyzw=arm.base_orientation_xyzw,
            flow=True, extra={"source": f"solecell robot {traj_path.name}",
                              "input_frame": frame, "glue": dataclasses.asdict(s.glue)})
        if args.format == "csv":
            write_joints_csv(args.out, jt, flow_mm3_s=flow, info=info, force=args.force)
        else:
            write_ros2_bag(args.out, jt, flow_mm3_s=flow, info=info, force=args.force)
        log = execute(world, arm, jt, position_gain_1_s=profile.position_gain_1_s,
                      velocity_gain=profile.velocity_gain, realtime=args.gui)
    _report(args, frame, len(joints.params), jt, peaks, log, world.timestep_s)
    return 0


def _report(args, frame: str, ik_points: int, jt, peaks, log, timestep_s: float) -> None:
    import numpy as np

    s = log.summary()
    print(f"TRAJ.csv in the {frame} frame; IK at {ik_points} points along the path; "
          f"{len(jt.t_s)} samples, FK residual max {jt.position_residual_mm.max():.2g} mm / "
          f"{jt.orientation_residual_deg.max():.2g} deg")
    if jt.slowed:
        j, kind = peaks.worst
        ratio = (peaks.velocity_ratio if kind == "velocity" else peaks.acceleration_ratio)[j]
        print(f"re-timed within the joint limits: joint '{jt.joint_names[j]}' was at "
              f"{100 * ratio:.0f} % of its {kind} limit; duration "
              f"{jt.duration / jt.slowdown:.3f} s -> {jt.duration:.3f} s")
    m = jt.motion_summary()
    print(f"{'joint':<16} {'max |qd| rad/s':>15} {'limit':>7} {'max |qdd| rad/s2':>17} "
          f"{'limit':>7} {'max jerk rad/s3':>16}")
    acc_lim = m.get("acceleration_limit_rad_s2", {})
    for name in jt.joint_names:
        print(f"{name:<16} {m['max_velocity_rad_s'][name]:>15.3f} "
              f"{m['velocity_limit_rad_s'][name]:>7.3g} {m['max_acceleration_rad_s2'][name]:>17.3f} "
              f"{acc_lim.get(name, np.nan):>7.3g} {m['max_jerk_rad_s3'][name]:>16.4g}")
    print(f"execution: {s['duration_s']:.3f} s simulated at 1 step/{1e3 * timestep_s:g} ms "
          f"in {log.wall_s:.2f} s ({s['real_time_factor']:.0f}x real time)")
    print(f"tracking error: mean {s['error_mean_mm']:.3f} mm, max {s['error_max_mm']:.3f} mm; "
          f"orientation max {s['orientation_error_max_deg']:.3f} deg")
    print(f"TCP speed: mean {s['speed_mean_mm_s']:.1f} mm/s, max {s['speed_max_mm_s']:.1f} mm/s")
    print(f"wrote {args.out}" + (f" and {Path(args.out).with_suffix('.json')}"
                                 if args.format == "csv" else " (ROS 2 bag)"))
