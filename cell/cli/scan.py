"""``solecell scan``: carry a sole through the laser-line scanner and write its point cloud."""

from __future__ import annotations

from pathlib import Path

from ._common import (
    add_setting_options,
    apply_setting_options,
    nonnegative_float,
    nonnegative_int,
    option_for,
    positive_float,
    unit_float,
)


def options() -> dict:
    """flag -> (settings path, help, argparse kwargs); defaults come from the settings classes."""
    from ..scanner import CASTERS
    from ..sole import SIDES

    return {
        "--size": ("sole.size_eu", "scan a generated sole of this EU size (without --mesh)",
                   dict(type=positive_float)),
        "--side": ("sole.side", "side of the generated sole", dict(choices=SIDES)),
        "--noise": ("scanner.noise_mm", "range noise sigma [mm]",
                    dict(type=nonnegative_float, metavar="MM")),
        "--dropout": ("scanner.dropout", "point dropout probability", dict(type=unit_float)),
        "--speed": ("conveyor.speed_mm_s", "belt speed [mm/s]",
                    dict(type=positive_float, metavar="MM_S")),
        "--rate": ("scanner.rate_hz", "profile rate [Hz]", dict(type=positive_float, metavar="HZ")),
        "--spacing": ("scanner.spacing_mm", "laser ray spacing across the belt [mm]",
                      dict(type=positive_float, metavar="MM")),
        "--yaw": ("pose.yaw_deg", "sole yaw on the belt [deg]", dict(metavar="DEG")),
        "--x": ("pose.x_mm", "sole x offset on the belt [mm]", dict(metavar="MM")),
        "--y": ("pose.y_mm", "sole y offset on the belt [mm]", dict(metavar="MM")),
        "--jitter": ("scanner.belt_jitter", "belt speed jitter", {}),
        "--compensation": ("scanner.encoder_compensation",
                           "stitch with the encoder (else nominal speed x time)", {}),
        "--caster": ("scanner.caster", "ray caster", dict(choices=CASTERS)),
        "--threads": ("scanner.threads", "ray-casting threads, 0 = all cores",
                      dict(type=nonnegative_int)),
    }


def _defaults():
    from types import SimpleNamespace

    from ..conveyor import ConveyorConfig, SolePose
    from ..scanner import ScannerConfig
    from ..sole import SoleSpec

    return SimpleNamespace(sole=SoleSpec(), scanner=ScannerConfig(), conveyor=ConveyorConfig(),
                           pose=SolePose())


HELP = "scan a sole on the conveyor into a point cloud (PLY + JSON)"
"""The line ``solecell --help`` shows for ``scan``."""


def add_parser(subparsers) -> None:
    """Register ``solecell scan``."""
    p = subparsers.add_parser(
        "scan", help=HELP,
        description="Scan a sole mesh (or a generated sole) with the simulated laser-line "
                    "profiler while the conveyor carries it. Writes the cloud (PLY, mm) and a "
                    "JSON of the scan settings and the sole's pose on the belt beside it.")
    p.add_argument("--mesh", type=Path, help="sole mesh (STL, OBJ, PLY; mm)")
    p.add_argument("-o", "--out", type=Path, required=True, metavar="CLOUD.ply",
                   help="point cloud file (.ply); the JSON goes beside it")
    p.add_argument("--frame", choices=("sole", "belt"), default="sole",
                   help="points in the sole mesh's own coordinates (default) or the belt frame")
    add_setting_options(p, _defaults(), options())
    p.add_argument("--seed", type=int, default=0, help="seed of noise, dropouts, jitter, pose")
    p.add_argument("--random-pose", action="store_true",
                   help="draw the pose from the seed (+-20 mm, +-30 mm, +-30 deg)")
    p.add_argument("--plot", action="store_true", help="also write CLOUD.png (top view)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=run)


def run(args) -> int:
    """Load or make the sole, scan it, write the cloud, JSON and optional PNG; returns 0."""
    from ..errors import LimitError

    try:
        return _run(args)
    except LimitError as exc:  # name the option behind the limit
        flag = option_for(getattr(exc, "name", None), options())
        if flag:
            exc.args = (f"{flag}: {exc}", *exc.args[1:])
        raise


def _run(args) -> int:
    from dataclasses import asdict

    import numpy as np

    from ..conveyor import ConveyorConfig, SolePose
    from ..errors import InputError
    from ..io import check_writable
    from ..scanner import ScannerConfig, plot_scan, scan
    from ..sole import SoleSpec, load_sole, make_sole

    if args.mesh is not None and (args.sole__side is not None or args.sole__size_eu is not None):
        raise InputError("--size and --side describe a generated sole; they cannot go with --mesh")
    outs = [args.out, args.out.with_suffix(".json")] + ([args.out.with_suffix(".png")]
                                                        if args.plot else [])
    for path in outs:  # fail before the work, and never leave half the outputs
        check_writable(path, args.force)
    d = apply_setting_options(args, {k: asdict(v) for k, v in vars(_defaults()).items()},
                              options())
    scanner, conveyor = ScannerConfig(**d["scanner"]), ConveyorConfig(**d["conveyor"])
    rng = np.random.default_rng(args.seed)
    sole = load_sole(args.mesh) if args.mesh is not None else make_sole(SoleSpec(**d["sole"]))
    pose = SolePose.random(rng) if args.random_pose else SolePose(**d["pose"])
    result = scan(sole, scanner=scanner, conveyor=conveyor,
                  pose=pose, rng=rng, progress=False)
    extra = {"seed": args.seed, "mesh": str(args.mesh) if args.mesh else None,
             "sole_spec": None if sole.spec is None else vars(sole.spec)}
    cloud, side = result.save(args.out, frame=args.frame, force=args.force, extra=extra)
    print(f"scanned {len(result.profile_encoder_mm)} profiles: {len(result.points_belt)} points "
          f"({int(result.on_sole.sum())} on the sole), pose x={pose.x_mm:.1f} mm "
          f"y={pose.y_mm:.1f} mm yaw={pose.yaw_deg:.1f} deg")
    print(f"wrote {cloud}\nwrote {side}")
    if args.plot:
        png = plot_scan(result, args.out.with_suffix(".png"), frame=args.frame,
                        sole=sole if args.frame == "sole" else None, force=args.force)
        print(f"wrote {png}")
    return 0
