"""``solecell knots``: a scanned cloud (or a mesh, scanned first) -> knots CSV with tool frames."""

from __future__ import annotations

from pathlib import Path

from ._common import knot_count, nonnegative_float, positive_float, unit_float

HELP = "find the rim in a point cloud and write N knots with tool frames (CSV)"
"""The line ``solecell --help`` shows for ``knots``."""


def add_parser(subparsers) -> None:
    """Register ``solecell knots``."""
    p = subparsers.add_parser(
        "knots", help=HELP,
        description="Find the sole's rim in a scanned point cloud (belt removed, outliers "
                    "removed, rim ordered counter-clockwise from the heel), move it inward by "
                    "--margin along the top surface, and write N knots at equal arc length with "
                    "their tool frames: x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz (tangent, surface "
                    "normal; inward = normal x tangent), loop not repeated. With --mesh, the mesh "
                    "is scanned first with the default scanner settings.")
    p.add_argument("cloud", nargs="?", type=Path, metavar="CLOUD.ply",
                   help="point cloud (PLY, PCD, XYZ, or CSV with x_mm,y_mm,z_mm), mm, z up")
    p.add_argument("--mesh", type=Path, metavar="SOLE.stl",
                   help="scan this sole mesh (STL, OBJ, PLY; mm) instead of reading a cloud; "
                        "knots come out in the mesh's own coordinates")
    p.add_argument("-o", "--out", type=Path, required=True, metavar="KNOTS.csv",
                   help="knots CSV to write")
    count = p.add_mutually_exclusive_group()
    count.add_argument("--n", type=knot_count, default=85,
                       help="number of knots (default 85; the paper: 169, 85, 43)")
    count.add_argument("--tolerance", type=positive_float, metavar="MM",
                       help="instead of --n: the fewest knots whose planned path stays within "
                            "MM of the rim")
    p.add_argument("--beta", type=unit_float, default=1.0,
                   help="knot-time exponent of the planner, for --tolerance (default 1)")
    p.add_argument("--margin", type=nonnegative_float, default=0.0, metavar="MM",
                   help="glue path inside the rim along the top surface, mm (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the scanner noise (--mesh)")
    p.add_argument("--plot", type=Path, metavar="FIG.png",
                   help="also draw the cloud from above with the knots numbered")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=run)


def run(args) -> int:
    """Read or scan the cloud, find the knots, write the CSV (and figure); returns 0."""
    import numpy as np

    from ..errors import InputError
    from ..io import check_writable, read_point_cloud
    from ..knots import knots_from_cloud, plot_knots

    if (args.cloud is None) == (args.mesh is None):
        raise InputError("give either a point cloud CLOUD.ply or --mesh SOLE.stl (not both)")
    for path in [args.out] + ([args.plot] if args.plot else []):
        check_writable(path, args.force)  # fail before the work
    if args.mesh is not None:
        from ..scanner import scan
        from ..sole import load_sole

        sole = load_sole(args.mesh)
        cloud = scan(sole, rng=np.random.default_rng(args.seed)).points("sole")
        source = f"{args.mesh} (scanned, {len(cloud)} points)"
    else:
        cloud = read_point_cloud(args.cloud)
        source = f"{args.cloud} ({len(cloud)} points)"
    knots = knots_from_cloud(cloud, None if args.tolerance else args.n, margin_mm=args.margin,
                             tolerance_mm=args.tolerance, beta=args.beta)
    knots.to_csv(args.out, force=args.force)
    if args.plot:
        plot_knots(knots, args.plot, cloud=cloud, force=args.force)
    print(f"{source}: {knots.n} knots, loop {knots.spacing_mm.sum():.1f} mm, margin "
          f"{args.margin:g} mm -> {args.out}" + (f", {args.plot}" if args.plot else ""))
    return 0
