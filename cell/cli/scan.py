"""``solecell scan``: carry a sole through the laser-line scanner and write its point cloud."""

from __future__ import annotations

from pathlib import Path

from ._common import nonnegative_float, nonnegative_int, positive_float, unit_float


def add_parser(subparsers) -> None:
    """Register ``solecell scan``."""
    p = subparsers.add_parser(
        "scan", help="scan a sole on the conveyor into a point cloud (PLY + JSON)",
        description="Scan a sole mesh (or a generated sole) with the simulated laser-line "
                    "profiler while the conveyor carries it. Writes the cloud (PLY, mm) and a "
                    "JSON of the scan settings and the sole's pose on the belt beside it.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--mesh", type=Path, help="sole mesh (STL, OBJ, PLY; mm)")
    src.add_argument("--size", type=positive_float, default=None,
                     help="scan a generated sole of this EU size (default 42 without --mesh)")
    p.add_argument("--side", choices=("left", "right"), default=None,
                   help="side of the generated sole (default right)")
    p.add_argument("-o", "--out", type=Path, required=True, metavar="CLOUD.ply",
                   help="point cloud file (.ply); the JSON goes beside it")
    p.add_argument("--frame", choices=("sole", "belt"), default="sole",
                   help="points in the sole mesh's own coordinates (default) or the belt frame")
    p.add_argument("--noise", type=nonnegative_float, default=0.05, metavar="MM",
                   help="range noise sigma in mm (default 0.05)")
    p.add_argument("--dropout", type=unit_float, default=0.005, help="point dropout probability")
    p.add_argument("--speed", type=positive_float, default=100.0, metavar="MM_S",
                   help="belt speed in mm/s (default 100)")
    p.add_argument("--rate", type=positive_float, default=500.0, metavar="HZ",
                   help="profile rate in Hz (default 500)")
    p.add_argument("--spacing", type=positive_float, default=0.25, metavar="MM",
                   help="laser ray spacing across the belt in mm (default 0.25)")
    p.add_argument("--seed", type=int, default=0, help="seed of noise, dropouts, jitter, pose")
    p.add_argument("--yaw", type=float, default=0.0, metavar="DEG", help="sole yaw on the belt")
    p.add_argument("--x", type=float, default=0.0, metavar="MM", help="sole x offset on the belt")
    p.add_argument("--y", type=float, default=0.0, metavar="MM", help="sole y offset on the belt")
    p.add_argument("--random-pose", action="store_true",
                   help="draw the pose from the seed (+-20 mm, +-30 mm, +-30 deg)")
    p.add_argument("--jitter", action="store_true", help="belt speed jitter on")
    p.add_argument("--no-compensation", action="store_true",
                   help="stitch with nominal speed x time instead of the encoder")
    p.add_argument("--caster", choices=("open3d", "pybullet"), default="open3d",
                   help="ray caster (default open3d)")
    p.add_argument("--threads", type=nonnegative_int, default=0,
                   help="ray-casting threads, 0 = all cores")
    p.add_argument("--plot", action="store_true", help="also write CLOUD.png (top view)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=run)


def run(args) -> int:
    """Load or make the sole, scan it, write the cloud, JSON and optional PNG; returns 0."""
    import numpy as np

    from ..conveyor import ConveyorConfig, SolePose
    from ..errors import InputError
    from ..io import check_writable
    from ..scanner import ScannerConfig, plot_scan, scan
    from ..sole import SoleSpec, load_sole, make_sole

    if args.mesh is not None and args.side is not None:
        raise InputError("--side describes a generated sole; it cannot go with --mesh")
    outs = [args.out, args.out.with_suffix(".json")] + ([args.out.with_suffix(".png")]
                                                        if args.plot else [])
    for path in outs:  # fail before the work, and never leave half the outputs
        check_writable(path, args.force)
    rng = np.random.default_rng(args.seed)
    if args.mesh is not None:
        sole = load_sole(args.mesh)
    else:
        sole = make_sole(SoleSpec(size_eu=args.size or 42.0, side=args.side or "right"))
    pose = (SolePose.random(rng) if args.random_pose else SolePose(args.x, args.y, args.yaw))
    scanner = ScannerConfig(spacing_mm=args.spacing, rate_hz=args.rate, noise_mm=args.noise,
                            dropout=args.dropout, belt_jitter=args.jitter,
                            encoder_compensation=not args.no_compensation, caster=args.caster,
                            threads=args.threads)
    result = scan(sole, scanner=scanner, conveyor=ConveyorConfig(speed_mm_s=args.speed),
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
