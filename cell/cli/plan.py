"""``solecell plan``: knots CSV -> timed trajectory CSV (and a figure)."""

from __future__ import annotations

from ._common import name_option, positive_float, positive_int, unit_float

HELP = "plan a Catmull-Rom trajectory through knots (CSV)"
"""The line ``solecell --help`` shows for ``plan``."""


def add_parser(sub) -> None:
    p = sub.add_parser("plan", help=HELP,
                       description="Plan the paper's Catmull-Rom task-space trajectory through the "
                                   "knots of KNOTS.csv (header x_mm,y_mm,z_mm) and write it at the "
                                   "controller rate.")
    p.add_argument("knots", help="knots CSV with columns x_mm,y_mm,z_mm")
    p.add_argument("-o", "--output", required=True, help="trajectory CSV to write")
    p.add_argument("--beta", type=unit_float, default=1.0,
                   help="knot-time exponent: 0 uniform, 0.5 centripetal, 1 chordal (default 1)")
    p.add_argument("--v-max", type=positive_float, default=1000.0, help="speed limit [mm/s]")
    p.add_argument("--a-max", type=positive_float, default=2000.0, help="acceleration limit [mm/s^2]")
    p.add_argument("--rate", type=positive_float, default=1000.0, help="sample rate [Hz]")
    p.add_argument("--timing", choices=["uniform-scale", "time-optimal", "constant-speed"],
                   default="uniform-scale", help="timing law (default: the paper's uniform-scale)")
    p.add_argument("--speed", type=positive_float, help="cruise speed for constant-speed [mm/s]")
    p.add_argument("--closed", nargs="?", const="periodic", choices=["periodic", "paper"],
                   help="the knots form a loop: 'periodic' (C1 seam; default when given) or "
                        "'paper' (first knot repeated, rest to rest)")
    p.add_argument("--per-axis", action="store_true", help="limits per Cartesian axis, not norms")
    p.add_argument("--drop-duplicates", action="store_true",
                   help="drop consecutive duplicate knots instead of failing")
    p.add_argument("--grid", type=positive_int, default=2000, help="phase-plane grid intervals")
    p.add_argument("--plot", metavar="FIG.png", help="also draw path, speed and acceleration")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.set_defaults(func=run)


_FLAGS = {"v_max": "--v-max", "a_max": "--a-max", "speed": "--speed", "rate_hz": "--rate",
          "grid": "--grid", "beta": "--beta"}
"""The option behind each planner argument, for messages."""


def run(args) -> int:
    from ..errors import KnotError, LimitError
    from ..io import check_writable, read_points_csv
    from ..planner import plan, plot_trajectory

    check_writable(args.output, args.force)
    if args.plot:
        check_writable(args.plot, args.force)
    knots = read_points_csv(args.knots)
    try:  # warnings (an absurd plan, dropped duplicates) are printed by cell.cli.main
        traj = plan(knots, beta=args.beta, v_max=args.v_max, a_max=args.a_max, timing=args.timing,
                    closed=args.closed or False, speed=args.speed, per_axis=args.per_axis,
                    drop_duplicates=args.drop_duplicates, grid=args.grid)
        traj.times(args.rate)  # the sample count is checked before anything is written
    except KnotError as exc:  # the option, not the API's argument
        exc.args = (str(exc).replace("pass drop_duplicates=True", "pass --drop-duplicates"),)
        raise
    except LimitError as exc:
        name_option(exc, _FLAGS)
        raise
    traj.to_csv(args.output, args.rate, force=args.force)
    if args.plot:
        plot_trajectory(traj, args.plot, rate_hz=args.rate, force=args.force)
    print(f"{len(traj.knots)} knots, {traj.timing}, beta={traj.beta:g}: duration {traj.duration:.4f} s, "
          f"length {traj.arc_length():.2f} mm, max speed {traj.max_speed():.2f} mm/s, "
          f"max acceleration {traj.max_acceleration():.2f} mm/s^2 -> {args.output}")
    return 0
