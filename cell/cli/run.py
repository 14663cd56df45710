"""``solecell run``: one full cell cycle (sole -> scan -> knots -> plan -> robot + glue -> bead)."""

from __future__ import annotations

from ._common import nonnegative_float, positive_float, positive_int, unit_float

# option -> (RunSettings path, argparse kwargs); None default = "take the settings' value"
_OPTIONS = {
    "--size": ("sole.size_eu", dict(type=float, help="EU size 35..48 of the generated sole (default 42)")),
    "--side": ("sole.side", dict(choices=["left", "right"], help="left or right sole (default left)")),
    "--seed": ("seed", dict(type=int, help="the run's seed (default 0)")),
    "--mesh": ("mesh", dict(metavar="SOLE.stl", help="a user mesh in mm instead of a generated sole")),
    "--yaw": ("pose.yaw_deg", dict(type=float, metavar="DEG", help="the sole's yaw on the belt")),
    "--offset-y": ("pose.y_mm", dict(type=float, metavar="MM", help="the sole's offset across the belt")),
    "--margin": ("margin_mm", dict(type=nonnegative_float, metavar="MM",
                                   help="glue path this far inside the rim (default 3)")),
    "--noise": ("scanner.noise_mm", dict(type=nonnegative_float, metavar="MM",
                                         help="scanner depth noise sigma (default 0.05)")),
    "--n": ("n_knots", dict(type=positive_int, metavar="KNOTS", help="knots (default 85)")),
    "--knot-spacing": ("knot_spacing", dict(choices=["arc", "scan-lines"],
                                            help="knots at equal arc length (default) or equal "
                                                 "belt travel, like raw scanner points")),
    "--beta": ("beta", dict(type=unit_float, help="knot-time exponent 0..1 (default 1)")),
    "--timing": ("timing", dict(choices=["uniform-scale", "time-optimal", "constant-speed"],
                                help="timing law (default constant-speed)")),
    "--closed": ("closed", dict(choices=["periodic", "paper"],
                                help="loop mode: periodic (C1 seam, default) or paper")),
    "--v-max": ("v_max_mm_s", dict(type=positive_float, help="TCP speed limit [mm/s] (default 500)")),
    "--a-max": ("a_max_mm_s2", dict(type=positive_float,
                                    help="TCP acceleration limit [mm/s^2] (default 2000)")),
    "--speed": ("speed_mm_s", dict(type=positive_float, help="gluing speed [mm/s] (default 100)")),
    "--flow-mode": ("glue.flow_mode", dict(choices=["constant", "speed-synchronised"],
                                           help="glue flow mode (default speed-synchronised)")),
    "--flow": ("glue.flow_mm3_s", dict(type=positive_float, metavar="MM3_S", help="glue flow [mm^3/s]")),
    "--tilt": ("tilt_deg", dict(type=float, metavar="DEG", help="nozzle tilt toward the inside")),
    "--lead": ("lead_deg", dict(type=float, metavar="DEG", help="nozzle lead (+) / lag (-) angle")),
    "--standoff": ("standoff_mm", dict(type=nonnegative_float, metavar="MM",
                                       help="nozzle tip height above the glue path (default 5)")),
    "--urdf": ("urdf", dict(metavar="PATH", help="another arm URDF (with --tool-link)")),
    "--tool-link": ("tool_link", dict(metavar="NAME", help="the URDF's TCP link (default tcp)")),
}
_FLAGS = {"--random-sole": ("random_sole", "draw size, side and shape from the seed"),
          "--random-pose": ("random_pose", "draw the pose on the belt from the seed")}


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="one full cell cycle into a run folder",
                       description="Run the whole cell: a sole on the belt is scanned, its rim "
                                   "becomes knots, a trajectory is planned through them, the arm "
                                   "follows it dispensing glue, and the bead is measured. Writes "
                                   "settings, files, figures and report.md into one new folder.")
    p.add_argument("--out", metavar="DIR", help="run folder to create (default runs/run-DATE-TIME)")
    p.add_argument("--config", metavar="settings.json",
                   help="reproduce a run from its settings.json (options given as well override it)")
    for opt, (_, kw) in _OPTIONS.items():
        p.add_argument(opt, default=None, **kw)
    for opt, (_, help_) in _FLAGS.items():
        p.add_argument(opt, action="store_true", default=None, help=help_)
    p.add_argument("--gui", action="store_true", help="watch in the PyBullet GUI (real time)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _settings(args):
    from ..cellrun import RunSettings

    d = (RunSettings.from_json(args.config) if args.config else RunSettings()).to_dict()
    given = [(key, getattr(args, opt.lstrip("-").replace("-", "_")))
             for opt, (key, _) in {**_OPTIONS, **{k: (v[0], None) for k, v in _FLAGS.items()}}.items()]
    for key, value in given:
        if value is None:
            continue
        node = d
        *parents, leaf = key.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = value
    return RunSettings.from_dict(d)


def run(args) -> int:
    import time
    from pathlib import Path

    from ..cellrun import run_cell

    settings = _settings(args)
    out = Path(args.out) if args.out else Path("runs") / time.strftime("run-%Y%m%d-%H%M%S")
    print(f"solecell run -> {out}")
    res = run_cell(settings, out, gui=args.gui, progress=not args.no_progress)
    width = max(len(k) for k in res.summary)
    print(f"\n{'stage':<10} {'wall s':>8}")
    for k, v in res.timings_s.items():
        print(f"{k:<10} {v:>8.2f}")
    print()
    for k, v in res.summary.items():
        print(f"{k:<{width}}  {v:.4g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    print(f"\nreport: {out / 'report.md'}")
    return 0
