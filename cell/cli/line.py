"""``solecell line``: a stream of soles through scanner and robot station on one belt."""

from __future__ import annotations

from ._common import (
    add_setting_options,
    apply_setting_options,
    nonnegative_float,
    positive_float,
    show_progress,
)

LINE_MODES = ("stop-and-go", "tracking", "both")


def options() -> dict:
    """flag -> (LineSettings path, help, argparse kwargs); defaults from ``LineSettings()``."""
    return {
        "--parts": ("parts", "number of soles", {}),
        "--seed": ("seed", "the line's seed (soles, poses, noise, glue)", {}),
        "--belt-speed": ("cell.conveyor.speed_mm_s", "belt speed [mm/s]",
                         dict(type=positive_float, metavar="MM_S")),
        "--gap": ("gap_mm", "belt length between one sole's heel and the next one's toe [mm]",
                  dict(type=nonnegative_float, metavar="MM")),
        "--meshes": ("meshes", "a folder of sole meshes (STL/OBJ/PLY in mm) instead of random "
                     "soles", dict(metavar="DIR")),
        "--transit": ("transit_s", "the arm's move between two parts [s]",
                      dict(type=nonnegative_float, metavar="S")),
        "--workers": ("workers", "worker processes (2: the next part is planned while one is "
                      "glued)", {}),
        "--latency": ("cell.tracking.latency_s", "encoder latency in tracking mode [s]",
                      dict(type=nonnegative_float, metavar="S")),
        "--tracking-max-tilt": ("cell.tracking.max_tilt_deg", "tracking: the nozzle leans at "
                                "most this far from vertical across the path [deg]",
                                dict(metavar="DEG")),
    }


HELP = "a stream of soles through scanner and station: parts/hour"
"""The line ``solecell --help`` shows for ``line``."""


def add_parser(sub) -> None:
    from ..line import LineSettings

    p = sub.add_parser("line", help=HELP,
                       description="Send N soles down one belt: the scanner scans part k+1 while "
                                   "the robot glues part k, the belt stopping at the station "
                                   "(stop-and-go) or running on (tracking). Writes line.json, "
                                   "timeline.png and a run folder per part; prints parts per "
                                   "hour for each mode.")
    p.add_argument("--out", metavar="DIR", help="line folder to create (default "
                   "runs/line-DATE-TIME; with --mode both, one subfolder per mode)")
    p.add_argument("--mode", choices=LINE_MODES, default="both",
                   help="stop-and-go, tracking, or both one after the other (default: both)")
    add_setting_options(p, LineSettings(), options())
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import dataclasses
    import time
    from pathlib import Path

    from ..line import LineSettings, run_line

    base = LineSettings.from_dict(apply_setting_options(args, LineSettings().to_dict(), options()))
    out = Path(args.out) if args.out else Path("runs") / time.strftime("line-%Y%m%d-%H%M%S")
    modes = ("stop-and-go", "tracking") if args.mode == "both" else (args.mode,)
    if args.mode == "both" and (out.exists() or out.is_symlink()):
        from ..errors import OutputExistsError

        raise OutputExistsError(out)
    rows = []
    for mode in modes:
        where = out / mode if args.mode == "both" else out
        print(f"solecell line ({mode}) -> {where}")
        res = run_line(dataclasses.replace(base, mode=mode), where, progress=show_progress(args))
        rows.append(res.summary)
    print()
    head = ("mode", "belt mm/s", "parts/h", "robot busy", "stops", "coverage", "|offset| mm",
            "width std mm", "wall s", "pipelining")
    print("  ".join(f"{h:>12}" for h in head))
    for s in rows:
        vals = (s["mode"], f"{s['belt_speed_mm_s']:g}", f"{s['parts_per_hour']:.0f}",
                f"{100 * s['robot_utilisation']:.0f} %", str(s["belt_stops"]),
                f"{s['coverage_min']:.3f}", f"{s['offset_abs_mean_mm']:.3f}",
                f"{s['width_std_mm']:.3f}", f"{s['wall_s']:.0f}",
                f"{s['pipelining_speedup']:.2f}x")
        print("  ".join(f"{v:>12}" for v in vals))
    print(f"\npipelining: wall time of the parts' tasks / the line's wall time, with "
          f"{base.workers} worker process(es)")
    return 0
