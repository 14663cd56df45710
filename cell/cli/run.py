"""``solecell run``: one full cell cycle (sole -> scan -> knots -> plan -> robot + glue -> bead)."""

from __future__ import annotations

from ._common import (
    add_setting_options,
    apply_setting_options,
    finite_float,
    nonnegative_float,
    option_for,
    positive_float,
    positive_int,
    show_progress,
    unit_float,
)


def options() -> dict:
    """flag -> (RunSettings path, help, argparse kwargs); defaults come from ``RunSettings()`` and
    choices from the modules' vocabularies, so each lives in one place."""
    from ..cellrun import CLOSED_LOOPS
    from ..dispenser import FLOW_MODES
    from ..jointlimits import JOINT_LIMIT_ACTIONS
    from ..knots import KNOT_SPACINGS
    from ..planner import TIMING_LAWS
    from ..sole import SIDES
    from ..tracking import MODES

    return {
        "--size": ("sole.size_eu", "EU size 35..48 of the generated sole", {}),
        "--side": ("sole.side", "left or right sole", dict(choices=SIDES)),
        "--seed": ("seed", "the run's seed", {}),
        "--mesh": ("mesh", "a user mesh in mm instead of a generated sole", dict(metavar="SOLE.stl")),
        "--random-sole": ("random_sole", "draw size, side and shape from the seed", {}),
        "--random-pose": ("random_pose", "draw the pose on the belt from the seed", {}),
        "--yaw": ("pose.yaw_deg", "the sole's yaw on the belt [deg]", dict(metavar="DEG")),
        "--offset-y": ("pose.y_mm", "the sole's offset across the belt [mm]", dict(metavar="MM")),
        "--margin": ("margin_mm", "glue path this far inside the rim [mm]",
                     dict(type=nonnegative_float, metavar="MM")),
        "--noise": ("scanner.noise_mm", "scanner depth noise sigma [mm]",
                    dict(type=nonnegative_float, metavar="MM")),
        "--n": ("n_knots", "knots (the paper: 169, 85, 43)", dict(type=positive_int, metavar="KNOTS")),
        "--knot-spacing": ("knot_spacing", "knots at equal arc length, at equal belt travel, or "
                           "every k-th of the scanner's own rim points (the paper's)",
                           dict(choices=KNOT_SPACINGS)),
        "--beta": ("beta", "knot-time exponent 0..1", dict(type=unit_float)),
        "--timing": ("timing", "timing law",
                     dict(choices=TIMING_LAWS)),
        "--closed": ("closed", "loop mode: periodic (C1 seam) or paper (first knot repeated)",
                     dict(choices=CLOSED_LOOPS)),
        "--v-max": ("v_max_mm_s", "TCP speed limit [mm/s]", dict(type=positive_float)),
        "--a-max": ("a_max_mm_s2", "TCP acceleration limit [mm/s^2]", dict(type=positive_float)),
        "--speed": ("speed_mm_s", "gluing speed [mm/s]", dict(type=positive_float)),
        "--rate": ("rate_hz", "controller rate [Hz]", dict(type=positive_float)),
        "--flow-mode": ("glue.flow_mode", "glue flow mode",
                        dict(choices=FLOW_MODES)),
        "--flow": ("glue.flow_mm3_s", "glue flow [mm^3/s]", dict(type=positive_float, metavar="MM3_S")),
        "--tilt": ("tilt_deg", "nozzle tilt toward the inside [deg]", dict(metavar="DEG")),
        "--lead": ("lead_deg", "nozzle lead (+) / lag (-) angle [deg]", dict(metavar="DEG")),
        "--standoff": ("standoff_mm", "nozzle tip height above the glue path [mm]",
                       dict(type=nonnegative_float, metavar="MM")),
        "--urdf": ("robot.urdf", "another arm URDF (with --tool-link); none = the built-in arm",
                   dict(metavar="PATH")),
        "--tool-link": ("robot.tool_link", "the URDF link the tool is on", dict(metavar="NAME")),
        "--tcp-offset": ("robot.tcp_offset_mm", "the nozzle tip in the tool link's frame [mm]",
                         dict(nargs=3, type=finite_float, metavar=("X", "Y", "Z"))),
        "--tcp-rpy": ("robot.tcp_rpy_deg", "the nozzle frame's roll, pitch, yaw in the tool "
                      "link's frame [deg]", dict(nargs=3, type=finite_float,
                                                 metavar=("R", "P", "Y"))),
        "--home": ("robot.home_rad", "the start configuration [rad], base joint first; none = "
                   "searched along the path", dict(nargs="+", type=finite_float, metavar="Q")),
        "--position-gain": ("robot.position_gain_1_s", "servo position gain [1/s]",
                            dict(type=positive_float, metavar="PER_S")),
        "--velocity-gain": ("robot.velocity_gain", "servo velocity gain 0..1",
                            dict(type=unit_float)),
        "--joint-accel": ("robot.joint_acceleration_limit_rad_s2", "joint acceleration limits "
                          "[rad/s^2], one per joint; none = 10 each",
                          dict(nargs="+", type=positive_float, metavar="A")),
        "--base-position": ("layout.base_position_mm", "the arm base's origin, world frame [mm]",
                            dict(nargs=3, type=finite_float, metavar=("X", "Y", "Z"))),
        "--base-quat": ("layout.base_orientation_xyzw", "the arm base's orientation, world frame "
                        "(quaternion x y z w)", dict(nargs=4, type=finite_float,
                                                     metavar=("X", "Y", "Z", "W"))),
        "--collisions": ("collisions.enabled", "check the arm's path for collisions before "
                         "execution", {}),
        "--clearance-warn": ("collisions.warn_clearance_mm", "warn for a clearance under this "
                             "[mm]", dict(type=positive_float, metavar="MM")),
        "--mode": ("mode", "stop the belt at the station, or glue on the moving belt",
                   dict(choices=MODES)),
        "--belt-speed": ("conveyor.speed_mm_s", "belt speed [mm/s] (scan, and tracking)",
                         dict(type=positive_float, metavar="MM_S")),
        "--latency": ("tracking.latency_s", "encoder latency in tracking mode [s]",
                      dict(type=nonnegative_float, metavar="S")),
        "--feedforward": ("tracking.feedforward", "compensate the encoder's latency with its "
                          "velocity (tracking mode)", {}),
        "--belt-jitter": ("tracking.belt_jitter", "the belt's speed jitters while tracked", {}),
        "--tracking-max-tilt": ("tracking.max_tilt_deg", "tracking: the nozzle leans at most "
                                "this far from vertical across the path [deg]",
                                dict(metavar="DEG")),
        "--joint-limits": ("joints.on_limit", "a plan breaking a joint limit is re-timed within "
                           "every limit or the run stops", dict(choices=JOINT_LIMIT_ACTIONS)),
        "--normal-smoothing": ("joints.normal_smoothing_mm", "sigma of the knot normals' "
                               "smoothing along the loop [mm]",
                               dict(type=nonnegative_float, metavar="MM")),
        "--max-tilt": ("joints.max_tilt_deg", "the most the nozzle leans from vertical [deg]",
                       dict(type=nonnegative_float, metavar="DEG")),
    }


HELP = "one full cell cycle into a run folder"
"""The line ``solecell --help`` shows for ``run``."""


def add_parser(sub) -> None:
    from ..cellrun import RunSettings

    p = sub.add_parser("run", help=HELP,
                       description="Run the whole cell: a sole on the belt is scanned, its rim "
                                   "becomes knots, a trajectory is planned through them, the arm "
                                   "follows it dispensing glue, and the bead is measured. Writes "
                                   "settings, files, figures and report.md into one new folder.")
    p.add_argument("--out", metavar="DIR", help="run folder to create (default runs/run-DATE-TIME)")
    p.add_argument("--config", metavar="settings.json",
                   help="reproduce a run from its settings.json (options given as well override it)")
    add_setting_options(p, RunSettings(), options())
    from ..dispenser import GLUE_PRESETS

    p.add_argument("--dispenser", choices=list(GLUE_PRESETS), dest="glue_preset",
                   help="dispensing physics: ideal (no valve delay, lag or blob) or realistic "
                        "(the values of cell.dispenser.GLUE_PRESETS; default: the settings')")
    p.add_argument("--gui", action="store_true", help="watch in the PyBullet GUI (real time)")
    p.add_argument("--video", nargs="?", const="mp4", choices=("mp4", "gif"), default=None,
                   help="also render the cycle headless into cycle.mp4 (or cycle.gif); needs "
                        "imageio (pip install 'solecell[video]')")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--force", action="store_true",
                       help="replace --out if it is a run folder (never another folder); the old "
                            "run stays until the new one is complete")
    again.add_argument("--resume", action="store_true",
                       help="if --out holds a complete run of the same settings, do nothing; "
                            "refuse any other existing --out")
    p.set_defaults(func=run)


def settings_from_args(args):
    """The RunSettings of a command line: ``--config`` (or the defaults), then the options."""
    from ..cellrun import RunSettings
    from ..errors import InputError

    opts = options()
    d = (RunSettings.from_json(args.config) if args.config else RunSettings()).to_dict()
    if getattr(args, "glue_preset", None):
        from ..dispenser import GLUE_PRESETS

        d["glue"].update(GLUE_PRESETS[args.glue_preset])
    try:
        return RunSettings.from_dict(apply_setting_options(args, d, opts))
    except InputError as exc:  # name the option that carries the bad value
        flag = option_for(getattr(exc, "name", None), opts)
        if flag:
            exc.args = (f"{flag}: {exc}", *exc.args[1:])
        raise


def run(args) -> int:
    import time
    from pathlib import Path

    from ..cellrun import run_cell
    from ..errors import InputError, LimitError
    from ..limits import check_run
    from ..runfolder import check_replaceable, why_not_resumable

    settings = settings_from_args(args)
    out = Path(args.out) if args.out else Path("runs") / time.strftime("run-%Y%m%d-%H%M%S")
    if args.resume and (out.exists() or out.is_symlink()):
        why = why_not_resumable(out, settings)
        if why:
            raise InputError(f"cannot resume: {why}; use --force to replace it or another --out")
        print(f"{out}: a complete run with these settings is there already; nothing to do")
        return 0
    check_replaceable(out, args.force)  # everything that can fail at once, before any work
    try:
        check_run(settings)
        if args.gui:
            from ..world import check_display

            check_display()
        if args.video:
            from ..video import check_video

            check_video(args.video)
        print(f"solecell run -> {out}")
        res = run_cell(settings, out, gui=args.gui,
                       progress=show_progress(args), force=args.force,
                       video=args.video)
    except LimitError as exc:  # name the option behind the limit
        flag = option_for(exc.name, options())
        if flag:
            exc.args = (f"{flag}: {exc}", *exc.args[1:])
        raise
    width = max(len(k) for k in res.summary)
    print(f"\n{'stage':<10} {'wall s':>8}")
    for k, v in res.timings_s.items():
        print(f"{k:<10} {v:>8.2f}")
    print()
    for k, v in res.summary.items():
        print(f"{k:<{width}}  {v:.4g}" if isinstance(v, float) else
              f"{k:<{width}}  {'-' if v is None else v}")  # None: nothing measured (as report.md)
    for w in res.warnings:
        print(f"warning: {w}")
    print(f"\nreport: {out / 'report.md'}")
    return 0
