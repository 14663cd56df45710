"""``solecell sole``: generate a sole mesh with its ground-truth rim and glue path, and a PNG."""

from __future__ import annotations

from pathlib import Path

from ._common import nonnegative_float, positive_float

HELP = "generate a sole: mesh, rim, glue path, PNG"
"""The line ``solecell --help`` shows for ``sole``."""


def add_parser(subparsers) -> None:
    """Register ``solecell sole``."""
    p = subparsers.add_parser(
        "sole", help=HELP,
        description="Generate a parametric sole (watertight mesh in the sole frame, mm) with its "
                    "ground-truth rim and glue path. Writes OUT/sole.stl (or .ply), rim.csv, "
                    "glue_path.csv (x_mm,y_mm,z_mm + frames), sole.json and sole.png.")
    p.add_argument("--size", type=positive_float, default=None,
                   help="EU size 35..48 (default 42, or drawn when --seed is given)")
    p.add_argument("--side", choices=("left", "right"), default=None,
                   help="left or right sole (default right, or drawn when --seed is given)")
    p.add_argument("--seed", type=int, default=None,
                   help="draw a random shape (heights, draft, arch, cup edge, bumps) from this "
                        "seed; --size, --side and --cup keep what they say")
    p.add_argument("--cup", type=nonnegative_float, default=None, metavar="MM",
                   help="height of a raised cup edge along the rim in mm (default 0)")
    p.add_argument("--margin", type=nonnegative_float, default=0.0, metavar="MM",
                   help="glue path inward from the rim along the top surface, mm (default 0)")
    p.add_argument("--format", choices=("stl", "ply"), default="stl", help="mesh file format")
    p.add_argument("-o", "--out", type=Path, required=True, metavar="OUT_DIR",
                   help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=run)


def run(args) -> int:
    """Generate, save and plot the sole; returns 0."""
    import numpy as np

    from ..geometry import loop_length
    from ..io import check_writable
    from ..sole import SoleSpec, make_sole, plot_sole

    fixed = {k: v for k, v in (("size_eu", args.size), ("side", args.side),
                               ("cup_height_mm", args.cup)) if v is not None}
    if args.seed is None:
        spec = SoleSpec(**fixed)
    else:
        spec = SoleSpec.random(np.random.default_rng(args.seed), **fixed)
    sole = make_sole(spec, margin_mm=args.margin)
    png = args.out / "sole.png"
    check_writable(png, args.force)  # before anything is written: all or nothing
    paths = sole.save(args.out, force=args.force, fmt=args.format)
    plot_sole(sole, png, force=args.force)
    e, rim = sole.extent_mm, sole.rim if sole.rim is not None else np.zeros((0, 3))
    print(f"sole EU {spec.size_eu:g} {spec.side}: {e[0]:.1f} x {e[1]:.1f} x {e[2]:.1f} mm, "
          f"{len(sole.faces)} triangles, rim {loop_length(rim) if len(rim) else 0.0:.1f} mm "
          f"({len(rim)} points)")
    for p in (*paths.values(), png):
        print(f"wrote {p}")
    return 0
