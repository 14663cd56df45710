"""``solecell robot``: a task-space TCP trajectory -> joint trajectory (IK) -> execution in PyBullet.

Frames: TRAJ.csv and KNOTS.csv are in the sole frame (mm), with the sole lying on the belt
centred at the robot station (cell.station.CellLayout: world x = 800 mm, y = 0, no yaw). TRAJ.csv
needs ``t_s,x_mm,y_mm,z_mm`` (further columns such as velocities are ignored; a
``knot_phase`` column, the fractional knot index of each sample, is used when present). KNOTS.csv
gives the knot frames ``x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz`` for the nozzle orientation; without it
the nozzle points straight down. The output JOINTS.csv is ``t_s,q1_rad,...`` at the trajectory's
sample rate.
"""

from __future__ import annotations

from ._common import nonnegative_float

KNOT_COLUMNS = ("x_mm", "y_mm", "z_mm", "tx", "ty", "tz", "nx", "ny", "nz")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "robot", help="IK and PyBullet execution of a TCP trajectory on the station's arm",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("traj", metavar="TRAJ.csv", help="task-space trajectory (sole frame, mm)")
    p.add_argument("-o", "--out", required=True, metavar="JOINTS.csv",
                   help="joint trajectory to write (t_s, q1_rad, ...)")
    p.add_argument("--knots", metavar="KNOTS.csv",
                   help="knot frames (x_mm..z_mm, tx..tz, nx..nz) for the nozzle orientation")
    p.add_argument("--tilt", type=float, default=0.0, metavar="DEG",
                   help="nozzle tilt toward the inside of the loop, degrees (needs --knots)")
    p.add_argument("--lead", type=float, default=0.0, metavar="DEG",
                   help="nozzle lead (+) / lag (-) angle along the travel, degrees (needs --knots)")
    p.add_argument("--standoff", type=nonnegative_float, default=0.0, metavar="MM",
                   help="keep the nozzle tip this far back from the path along its axis (mm)")
    p.add_argument("--urdf", metavar="PATH", help="another arm URDF (default: urdf/arm6.urdf)")
    p.add_argument("--tool-link", metavar="NAME",
                   help="the URDF's TCP link (default 'tcp'; required with --urdf)")
    p.add_argument("--method", choices=("dls", "pybullet"), default="dls",
                   help="IK method (default: dls, the faster)")
    p.add_argument("--gui", action="store_true", help="watch in the PyBullet GUI (real time)")
    p.add_argument("--force", action="store_true", help="overwrite JOINTS.csv")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys

    import numpy as np

    from ..arm import DEFAULT_URDF, check_reach
    from ..checks import check_increasing
    from ..errors import InputError
    from ..execute import execute
    from ..geometry import project_to_loop
    from ..ik import solve_ik
    from ..io import check_writable, read_csv
    from ..limits import MAX_SAMPLES, check_cycle
    from ..plausible import check_path_on_knots
    from ..station import CellLayout, load_station
    from ..toolframes import nozzle_down, offset_along_tool, tool_rotations
    from ..world import World

    check_writable(args.out, args.force)
    if args.urdf and not args.tool_link:
        raise InputError("--urdf needs --tool-link NAME (the link whose frame is the TCP)")
    cols = read_csv(args.traj, ("t_s", "x_mm", "y_mm", "z_mm"))
    t = cols["t_s"]
    pos = np.column_stack([cols["x_mm"], cols["y_mm"], cols["z_mm"]])
    if len(t) > MAX_SAMPLES:
        raise InputError(f"{args.traj}: {len(t)} samples; at most {MAX_SAMPLES:.0e} "
                         "(cell.limits.MAX_SAMPLES)")
    try:
        check_increasing(t, "t_s")
    except InputError as exc:
        raise InputError(f"{args.traj}: {exc}") from None
    check_cycle(float(t[-1] - t[0]), "t_s")
    knots = None
    if args.knots:
        k = read_csv(args.knots, KNOT_COLUMNS)
        knots, tangents, normals = (np.column_stack([k[c] for c in KNOT_COLUMNS[i:i + 3]])
                                    for i in (0, 3, 6))
        if "knot_phase" in cols:
            phase = cols["knot_phase"]
        else:  # fractional knot index: the nearest spot on the closed knot polygon
            _, seg, frac = project_to_loop(pos, knots)
            phase = seg + frac
        check_path_on_knots(pos, knots, args.traj)
        rot = tool_rotations(normals, tangents, phase, tilt_deg=args.tilt, lead_deg=args.lead)
    else:
        if args.tilt or args.lead:
            raise InputError("--tilt and --lead need --knots (the knot frames give the normals)")
        rot = nozzle_down(len(pos))
        check_path_on_knots(pos, None, args.traj)
    pos = offset_along_tool(pos, rot, args.standoff)
    layout = CellLayout()
    pos_w, rot_w = layout.sole_to_world(pos, rot)

    with World(gui=args.gui) as world:
        if args.gui:
            conveyor = DEFAULT_URDF.parent / "conveyor.urdf"
            if conveyor.is_file():
                world.load_urdf(conveyor)
        arm = load_station(world, layout, args.urdf or DEFAULT_URDF, args.tool_link or "tcp")
        if knots is not None:
            check_reach(arm, layout.sole_to_world(knots), what="knot")
        jt = solve_ik(arm, pos_w, rot_w, t_s=t, method=args.method,
                      progress=sys.stderr.isatty())  # a bar for a person, not for a log file
        jt.to_csv(args.out, force=args.force)
        log = execute(world, arm, jt, realtime=args.gui)
    s = log.summary()
    print(f"IK ({jt.method}): {len(jt.t_s)} samples, residual max "
          f"{jt.position_residual_mm.max():.4f} mm / {jt.orientation_residual_deg.max():.4f} deg, "
          f"peak joint velocity {100 * jt.velocity_ratio:.0f} % of its limit")
    if jt.slowed:
        print(f"slowed down by {jt.slowdown:.3f}: the joint velocities exceeded their limits "
              f"(duration {t[-1] - t[0]:.3f} s -> {jt.duration:.3f} s)")
    print(f"execution: {s['duration_s']:.3f} s simulated at 1 step/{1e3 * world.timestep_s:g} ms "
          f"in {log.wall_s:.2f} s ({s['real_time_factor']:.0f}x real time)")
    print(f"tracking error: mean {s['error_mean_mm']:.3f} mm, max {s['error_max_mm']:.3f} mm; "
          f"orientation max {s['orientation_error_max_deg']:.3f} deg")
    print(f"TCP speed: mean {s['speed_mean_mm_s']:.1f} mm/s, max {s['speed_max_mm_s']:.1f} mm/s")
    print(f"wrote {args.out}")
    return 0
